"""The fit's own error, measured from split-half refits: the estimator against known
covariances, and the measurement against the simulator's hidden state."""

from __future__ import annotations

import numpy as np
import pytest

from tdcr_mdn.training.fit_noise import half_difference_covariance, measure_fit_noise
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
    """On the simulated lab the split-half covariance is the covariance of the full fit's
    error about its mean, measured from the simulator's true effective displacements (a
    diagnosis the real captures cannot have): its total variance, and its variance along
    the error's largest direction (the tendons' common mode), agree within the sampling
    error of 160 captures (measured: 0.85 and 0.84 of the true ones). The error's mean, a
    bias the halves share (0.15 mm of common mode here), is not fit noise: the model's mean
    offsets take it, like any other offset."""
    robot, split, settings, fitted, true = lab
    usable = fitted.usable(settings.max_residual)
    cov = (fitted.config, fitted.trial, fitted.commanded)
    noise, record = measure_fit_noise(robot, split, cov, usable, settings, seed=0)
    assert record["measured"] and record["captures"] >= 100
    taut = usable[:, None] & fitted.taut
    error = np.where(taut, fitted.effective - true, 0.0)
    error = np.where(taut, error - error.sum(0) / taut.sum(0), 0.0)
    pairs = taut.T.astype(float) @ taut
    actual = (error.T @ error) / (pairs - 1)
    largest = np.linalg.eigh(actual)[1][:, -1]
    ratio = np.trace(noise) / np.trace(actual)
    along = (largest @ noise @ largest) / (largest @ actual @ largest)
    assert 0.6 < ratio < 1.6 and 0.6 < along < 1.6, (ratio, along)
    assert abs(largest.sum()) / 2 > 0.95  # the common mode (1, 1, 1, 1) / 2
    np.testing.assert_allclose(record["sd_mm"], 1e3 * np.sqrt(np.diag(noise)))
    again, _ = measure_fit_noise(robot, split, cov, usable, settings, seed=0)
    np.testing.assert_array_equal(again, noise)  # seeded
    off, off_record = measure_fit_noise(
        robot, split, cov, usable, ActuationFitSettings(noise_captures=0), seed=0
    )
    assert off is None and off_record == {"measured": False, "captures": 0}
    with pytest.raises(ValueError, match=r"fitted captures are not this split's captures"):
        measure_fit_noise(robot, split, (cov[0][1:], *cov[1:]), usable, settings, seed=0)
