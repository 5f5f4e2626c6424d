"""HDR coverage: calibrated on its own samples, right direction when mis-scaled, clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.stats import chi2

from tdcr_mdn.evaluation import (
    DEFAULT_LEVELS,
    calibration_error,
    hdr_coverage,
    hdr_coverage_per_configuration,
    hdr_thresholds,
)
from tdcr_mdn.models import GaussianMixture


def test_coverage_of_own_samples_equals_levels(random_mixture, generator):
    gmm = random_mixture(3, 4, seed=0)
    x = gmm.sample(4000, generator=generator(1))
    cov = hdr_coverage(gmm, x, DEFAULT_LEVELS, n_samples=8000, seed=2)
    # MC error: binomial over 12000 points plus the threshold estimate, sd ~ 0.006.
    assert cov.shape == DEFAULT_LEVELS.shape
    np.testing.assert_allclose(cov, DEFAULT_LEVELS, atol=0.025)
    assert calibration_error(cov, DEFAULT_LEVELS) < 0.01


def test_broad_model_is_under_confident(random_mixture, scaled, generator):
    data = random_mixture(3, 3, seed=3)
    x = data.sample(3000, generator=generator(4))
    broad = scaled(data, 4.0)
    cov = hdr_coverage(broad, x, DEFAULT_LEVELS, n_samples=4000, seed=5)
    assert (cov > DEFAULT_LEVELS + 0.03).all(), cov - DEFAULT_LEVELS


def test_narrow_model_is_over_confident(random_mixture, scaled, generator):
    model = random_mixture(3, 3, seed=6)
    x = scaled(model, 4.0).sample(3000, generator=generator(7))
    cov = hdr_coverage(model, x, DEFAULT_LEVELS, n_samples=4000, seed=8)
    assert (cov < DEFAULT_LEVELS - 0.02).all(), cov - DEFAULT_LEVELS
    assert calibration_error(cov, DEFAULT_LEVELS) > 0.2


def test_thresholds_match_gaussian_closed_form():
    # For one Gaussian the a-HDR is the Mahalanobis ball of radius^2 = chi2_3.ppf(a), so
    # log t_a = log N(0) - 0.5 chi2_3.ppf(a).
    sd = np.array([1e-3, 2e-3, 4e-3])
    gmm = GaussianMixture.from_numpy(
        np.ones((1, 1)), np.zeros((1, 1, 3)), np.diag(1.0 / sd)[None, None]
    )
    levels = np.array([0.1, 0.5, 0.9])
    log_peak = -1.5 * np.log(2 * np.pi) - np.log(sd).sum()
    expected = log_peak - 0.5 * chi2.ppf(levels, df=3)
    got = hdr_thresholds(gmm, levels, n_samples=40000, seed=0)[0]
    # quantile of the Mahalanobis^2 to about 1 %, in log density units ~ 0.5 * 1 % * ppf.
    np.testing.assert_allclose(got, expected, atol=0.05)


def test_seeded_and_ragged_forms_agree(random_mixture, generator):
    gmm = random_mixture(2, 2, seed=9)
    x = gmm.sample(500, generator=generator(10)).numpy()
    sizes = [500, 320]
    clouds = [x[0, : sizes[0]], x[1, : sizes[1]]]
    mask = np.zeros((2, 500), dtype=bool)
    mask[0, : sizes[0]] = True
    mask[1, : sizes[1]] = True
    padded = x.copy()
    padded[1, sizes[1] :] = 1e3  # padding garbage must not count
    levels = [0.2, 0.6]
    from_list = hdr_coverage(gmm, clouds, levels, n_samples=2000, seed=11)
    from_mask = hdr_coverage(gmm, padded, levels, mask=mask, n_samples=2000, seed=11)
    np.testing.assert_array_equal(from_list, from_mask)
    per_config = hdr_coverage_per_configuration(gmm, clouds, levels, n_samples=2000, seed=11)
    assert per_config.shape == (2, 2)
    pooled = (per_config * np.array(sizes)[:, None]).sum(0) / sum(sizes)
    np.testing.assert_allclose(pooled, from_list)
    again = hdr_coverage(gmm, clouds, levels, n_samples=2000, seed=11)
    np.testing.assert_array_equal(again, from_list)


@pytest.mark.parametrize(
    "levels", [[0.0, 0.5], [0.5, 1.0], [-0.1], [1.5], [[0.5]], [], [float("nan")]]
)
def test_levels_outside_unit_interval_rejected(random_mixture, levels):
    gmm = random_mixture(1, 2, seed=0)
    with pytest.raises(ValueError, match="levels"):
        hdr_coverage(gmm, torch.zeros(1, 10, 3, dtype=torch.float64), levels)


def test_mismatched_shapes_rejected(random_mixture):
    gmm = random_mixture(2, 2, seed=0)
    levels = [0.5]
    with pytest.raises(ValueError, match="batch_size 2"):
        hdr_coverage(gmm, np.zeros((3, 10, 3)), levels)
    with pytest.raises(ValueError, match=r"\[B, N, 3\]"):
        hdr_coverage(gmm, np.zeros((2, 10, 2)), levels)
    with pytest.raises(ValueError, match="mask"):
        hdr_coverage(gmm, np.zeros((2, 10, 3)), levels, mask=np.ones((2, 9), dtype=bool))
    with pytest.raises(TypeError, match="mask"):
        hdr_coverage(gmm, np.zeros((2, 10, 3)), levels, mask=np.ones((2, 10)))
    with pytest.raises(ValueError, match="no \\(unmasked\\) points"):
        mask = np.ones((2, 10), dtype=bool)
        mask[1] = False
        hdr_coverage(gmm, np.zeros((2, 10, 3)), levels, mask=mask)
    with pytest.raises(TypeError, match="GaussianMixture"):
        hdr_coverage("not a mixture", np.zeros((2, 10, 3)), levels)
    with pytest.raises(ValueError, match="coverage"):
        calibration_error([0.5, 0.5], [0.5])
