"""The fit's own error, measured from split-half refits: the estimators against known
covariances, and the measurement against the simulator's hidden state."""

from __future__ import annotations

import numpy as np
import pytest

from tdcr_mdn.training.fit_noise import (
    half_difference_covariance,
    measure_fit_noise,
    noise_summary,
    sandwich_scale,
)
from tdcr_mdn.training.risk import ActuationFitSettings, fit_captures
from tests.helpers.lab import simulated_lab

NOISE = np.array([[1.0, 0.9, 0.8], [0.9, 1.0, 0.85], [0.8, 0.85, 1.2]]) * 1e-8  # m^2


def test_half_differences_estimate_one_fits_error() -> None:
    """Two independent fits' errors of covariance N: the estimate is N within Monte Carlo
    error (4 standard errors, from repeats) with 30 % of the entries missing; what the
    missing entries hold does not matter; a pair no capture observes gets no error."""
    estimates = []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        a, b = rng.multivariate_normal(np.zeros(3), NOISE, (2, 2000))
        observed = rng.random((2000, 3)) > 0.3
        estimate, pairs = half_difference_covariance(a - b, observed)
        junk = np.where(observed, a - b, 1.0)
        np.testing.assert_array_equal(half_difference_covariance(junk, observed)[0], estimate)
        np.testing.assert_array_equal(pairs, observed.T.astype(int) @ observed)
        estimates.append(estimate)
    estimates = np.array(estimates)
    error = estimates.std(axis=0, ddof=1)
    assert (np.abs(estimates[0] - NOISE) < 4 * error).all(), (estimates[0], NOISE)
    assert np.abs(estimates.mean(0) / NOISE - 1.0).max() < 0.05
    observed[:, 2] = False
    estimate, pairs = half_difference_covariance(a - b, observed)
    assert not estimate[2].any() and not estimate[:, 2].any() and not pairs[2].any()
    assert np.linalg.eigvalsh(estimate).min() >= -1e-20


def test_the_sandwich_scale_is_the_factor_the_estimates_are_off_by() -> None:
    """Each capture's two fits err with covariance ``c G`` where the fits report ``G``
    (different for every capture, 20 % of the entries unobserved): the estimate is ``c``
    within Monte Carlo error (4 standard errors of a mean of chi-square variables); a
    capture with nothing observed or a singular estimate is left out."""
    rng = np.random.default_rng(3)
    n, c = 3000, 2.3
    a = rng.normal(size=(n, 3, 3))
    g = 1e-8 * (a @ a.transpose(0, 2, 1) + 0.1 * np.eye(3))  # each half's reported G
    half = np.linalg.cholesky(c * g)
    d = np.einsum("cij,cj->ci", half, rng.standard_normal((n, 3))) - np.einsum(
        "cij,cj->ci", half, rng.standard_normal((n, 3))
    )
    observed = rng.random((n, 3)) > 0.2
    estimate, entries = sandwich_scale(d, 2 * g, observed)
    assert entries == observed.sum()
    assert abs(estimate - c) < 4 * c * np.sqrt(2 / entries), estimate
    dropped = int(observed[0].sum() + observed[1].sum())
    g[0] = 0.0  # singular: left out
    observed[1] = False  # nothing observed: left out
    again, fewer = sandwich_scale(d, 2 * g, observed)
    assert fewer == entries - dropped and abs(again - estimate) < 0.01 * c
    assert np.isnan(sandwich_scale(d[:1], 2 * g[:1], observed[:1])[0])


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A simulated lab data set (160 training captures), fitted like ``tdcr-train-risk``."""
    robot, result, truth = simulated_lab(
        tmp_path_factory.mktemp("noise"), name="noise", grid_points=5, n_configs=42, n_test=2,
        n_starts=4, shard_size=16,
    )  # fmt: skip
    settings = ActuationFitSettings(noise_captures=160)
    fitted = fit_captures(robot, result.train, settings)
    grid = np.asarray(result.train.meta["grid_indices"])
    true = np.array([truth[grid[c]][t] for c, t in zip(fitted.config, fitted.trial, strict=True)])
    return robot, result.train, settings, fitted, true


def test_split_halves_measure_the_fits_error_against_the_hidden_state(lab) -> None:
    """On the simulated lab, where the simulator's true effective displacements give the
    full fit's real error (a diagnosis the real captures cannot have), measured about its
    mean (the mean, a bias the halves share, 0.15 mm of common mode here, is not fit noise:
    the model's mean offsets take it, like any other offset):

    - the fit's own estimate times the measured scale follows the error from capture to
      capture: per tendon, the captures in the top quarter of the predicted variance err
      more than twice as much as those in the bottom quarter (measured 5.4 times, predicted
      8.3), and over all captures the predicted variance is the real one within the sampling
      error (measured 0.77 of it; the fit's estimate alone, 0.43). (The errors' Mahalanobis
      lengths are no test: along the directions the cloud sees best the fit's estimate is a
      few micrometres, and what is left there is the simulator's departure from the fit's
      rod, not noise of the fit);
    - the split-half covariance is the errors' average covariance (its total variance and
      its variance along the largest direction, the tendons' common mode)."""
    robot, split, settings, fitted, true = lab
    usable = fitted.usable(settings.max_residual)
    cov = (fitted.config, fitted.trial, fitted.commanded)
    scale, record = measure_fit_noise(robot, split, cov, usable, settings, seed=0)
    assert record["measured"] and record["captures"] >= 100 and record["scale"] == scale
    assert 1.2 < scale < 3.0  # the fit's estimate is too small by this
    taut = usable[:, None] & fitted.taut
    error = np.where(taut, fitted.effective - true, 0.0)
    error = np.where(taut, error - error.sum(0) / taut.sum(0), 0.0)
    predicted = scale * np.diagonal(fitted.covariance, axis1=1, axis2=2)[taut]
    actual_sq = error[taut] ** 2
    low, high = np.quantile(predicted, [0.25, 0.75])
    spread = actual_sq[predicted >= high].mean() / actual_sq[predicted <= low].mean()
    assert spread > 2.0, spread
    assert 0.6 < predicted.mean() / actual_sq.mean() < 1.6
    pairs = taut.T.astype(float) @ taut
    actual = (error.T @ error) / (pairs - 1)
    largest = np.linalg.eigh(actual)[1][:, -1]
    average = 1e-6 * np.array(record["split_half_covariance_mm2"])
    ratio = np.trace(average) / np.trace(actual)
    along = (largest @ average @ largest) / (largest @ actual @ largest)
    assert 0.6 < ratio < 1.6 and 0.6 < along < 1.6, (ratio, along)
    assert abs(largest.sum()) / 2 > 0.95  # the common mode (1, 1, 1, 1) / 2
    again, _ = measure_fit_noise(robot, split, cov, usable, settings, seed=0)
    assert again == scale  # seeded
    off, off_record = measure_fit_noise(
        robot, split, cov, usable, ActuationFitSettings(noise_captures=0), seed=0
    )
    assert off is None and off_record == {"measured": False, "captures": 0}
    with pytest.raises(ValueError, match=r"fitted captures are not this split's captures"):
        measure_fit_noise(robot, split, (cov[0][1:], *cov[1:]), usable, settings, seed=0)


def test_the_noise_summary_reads_each_tendons_spread() -> None:
    noise = np.zeros((4, 2, 2))
    noise[:, 0, 0] = np.array([1.0, 4.0, 9.0, 16.0]) * 1e-8
    noise[:, 1, 1] = 1e-8
    observed = np.array([[True, True], [True, False], [True, True], [True, False]])
    summary = noise_summary(noise, observed)
    np.testing.assert_allclose(summary["sd_mm"], [np.sqrt(7.5) * 0.1, 0.1])
    assert summary["sd_mm_max"] == max(summary["sd_mm"])
    np.testing.assert_allclose(summary["sd_mm_p10"][1], 0.1)
