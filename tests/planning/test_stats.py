"""Exact binomial intervals and the calibration scores of a collision-probability predictor."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import beta

from tdcr_mdn.planning.risk_validation import calibration
from tdcr_mdn.planning.stats import RateEstimate, clopper_pearson


@pytest.mark.parametrize(("k", "n"), [(0, 200), (3, 50), (50, 50), (17, 1000)])
def test_clopper_pearson_is_the_beta_quantile_interval(k: int, n: int) -> None:
    lower, upper = clopper_pearson(k, n, 0.95)
    want_lower = 0.0 if k == 0 else beta.ppf(0.025, k, n - k + 1)
    want_upper = 1.0 if k == n else beta.ppf(0.975, k + 1, n - k)
    assert lower == pytest.approx(want_lower, abs=1e-9)
    assert upper == pytest.approx(want_upper, abs=1e-9)


def test_the_interval_covers_the_truth_at_least_at_its_level() -> None:
    rng = np.random.default_rng(0)
    p, n = 0.03, 200
    hits = rng.binomial(n, p, size=4000)
    covered = [lo <= p <= hi for lo, hi in (clopper_pearson(int(k), n) for k in hits)]
    assert np.mean(covered) >= 0.95  # exact intervals are conservative


def test_rate_estimate_and_bad_counts() -> None:
    est = RateEstimate.from_counts(3, 60, n_unconverged=2)
    assert est.p == pytest.approx(0.05) and est.lower < 0.05 < est.upper
    assert est.to_dict()["n_unconverged"] == 2
    nothing = RateEstimate.from_counts(0, 0, n_unconverged=5)
    assert np.isnan(nothing.p) and (nothing.lower, nothing.upper) == (0.0, 1.0)
    with pytest.raises(ValueError, match="0 <= k <= n"):
        clopper_pearson(5, 3)


def test_calibration_scores() -> None:
    rng = np.random.default_rng(1)
    p = rng.uniform(0, 1, 2000)
    calibrated = rng.binomial(200, p) / 200
    good = calibration(p, calibrated)
    assert good.ece < 0.02 and good.spearman > 0.95
    # Brier: the expected squared error against each rollout's outcome
    assert good.brier == pytest.approx(
        np.mean((p - calibrated) ** 2 + calibrated * (1 - calibrated))
    )
    biased = calibration(p * 0.5, calibrated)
    assert biased.ece == pytest.approx(np.mean(calibrated - 0.5 * p), abs=0.02)
    assert biased.above_upper > 0.5  # without an interval, the prediction is its own limit
    ranked_only = calibration(np.sqrt(p), calibrated)
    assert ranked_only.spearman > 0.95 and ranked_only.ece > 0.1
    assert np.isnan(calibration(np.zeros(10), calibrated[:10]).spearman)  # constant: undefined
