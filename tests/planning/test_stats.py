"""Exact binomial intervals and the calibration scores of a collision-probability predictor."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import beta, binomtest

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


def test_significantly_above_counts_only_what_the_rollouts_cannot_explain() -> None:
    rng = np.random.default_rng(2)
    p = rng.uniform(0.05, 0.95, 2000)
    k = rng.binomial(200, p)
    observed = k / 200
    lower = [clopper_pearson(int(x), 200)[0] for x in k]
    # a perfect predictor whose interval is the truth itself: the naive share is about one
    # half (the rollouts' noise), the significant share at most the test's level
    n = np.full(len(p), 200)
    exact = calibration(p, observed, upper=p, observed_lower=lower, n_observed=n)
    assert 0.4 < exact.above_upper < 0.6 and exact.significantly_above < 0.03
    # ... and what a perfect predictor shows, from the binomial law alone
    assert exact.above_upper == pytest.approx(exact.above_upper_expected, abs=0.03)
    widened = calibration(p, observed, upper=np.minimum(p + 0.05, 1), n_observed=n)
    assert widened.above_upper == pytest.approx(widened.above_upper_expected, abs=0.02)
    assert widened.above_upper_expected < 0.2
    biased = calibration(0.7 * p, observed, upper=0.7 * p, observed_lower=lower, n_observed=n)
    assert biased.significantly_above > 0.5
    assert biased.above_upper > biased.above_upper_expected + 0.3
    assert calibration(p, observed).significantly_above is None
    # below the lower limit, and the width that buys the coverage
    band = calibration(p, observed, upper=p + 0.05, lower=p - 0.05)
    assert band.below_lower == pytest.approx(np.mean(observed < p - 0.05))
    assert 0.02 < band.below_lower < 0.15 and band.mean_width == pytest.approx(0.1)
    assert calibration(p, observed, upper=p).below_lower is None


def _exact(k: int, n: int, confidence: float) -> tuple[float, float]:
    """scipy's exact binomial interval, and the same from the beta quantiles (no shared code)."""
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    tail = (1 - confidence) / 2
    lower = 0.0 if k == 0 else beta.ppf(tail, k, n - k + 1)
    upper = 1.0 if k == n else beta.ppf(1 - tail, k + 1, n - k)
    assert (ci.low, ci.high) == pytest.approx((lower, upper), abs=1e-9)
    return ci.low, ci.high


@pytest.mark.parametrize(
    ("ks", "n", "confidence"),
    [([3, 7, 12], 80, 0.95), ([0, 1], 500, 0.9), ([40, 40, 37], 40, 0.99)],
)
def test_from_members_mean_rate_and_the_span_of_the_members_intervals(
    ks: list[int], n: int, confidence: float
) -> None:
    est = RateEstimate.from_members(ks, n, n_unconverged=4, confidence=confidence)
    limits = [_exact(k, n, confidence) for k in ks]
    assert est.p == pytest.approx(sum(ks) / len(ks) / n, rel=1e-12)
    assert est.lower == pytest.approx(min(lo for lo, _ in limits), abs=1e-9)
    assert est.upper == pytest.approx(max(hi for _, hi in limits), abs=1e-9)
    assert est.members == pytest.approx(tuple(k / n for k in ks), rel=1e-12)
    assert (est.n, est.n_unconverged, est.confidence) == (n, 4, confidence)
    # the interval holds every member's own estimate and interval, and the mean
    assert all(est.lower <= lo and hi <= est.upper for lo, hi in limits)
    assert est.lower <= est.p <= est.upper
    assert est.to_dict()["members"] == est.members


def test_from_members_of_one_is_from_counts_and_disagreement_widens() -> None:
    one, plain = RateEstimate.from_members([9], 120), RateEstimate.from_counts(9, 120)
    fields = ("p", "lower", "upper", "k", "n", "confidence")
    assert [getattr(one, f) for f in fields] == [getattr(plain, f) for f in fields]
    assert one.members == (9 / 120,) and plain.members == ()
    agree = RateEstimate.from_members([9, 9, 9], 120)
    disagree = RateEstimate.from_members([2, 9, 16], 120)
    assert agree.p == disagree.p == pytest.approx(9 / 120)
    assert (agree.lower, agree.upper) == pytest.approx((plain.lower, plain.upper))
    assert disagree.lower < agree.lower and disagree.upper > agree.upper


def test_from_members_without_trials_or_members() -> None:
    nothing = RateEstimate.from_members([0, 0, 0], 0, n_unconverged=7)
    assert np.isnan(nothing.p) and (nothing.lower, nothing.upper) == (0.0, 1.0)
    assert nothing.n == 0 and nothing.n_unconverged == 7
    assert len(nothing.members) == 3 and all(np.isnan(m) for m in nothing.members)
    with pytest.raises(ValueError, match="from_members: no estimates"):
        RateEstimate.from_members([], 10)
    with pytest.raises(ValueError, match=r"k=11, n=10: need 0 <= k <= n"):
        RateEstimate.from_members([3, 11], 10)
    with pytest.raises(ValueError, match="k=1, n=0"):
        RateEstimate.from_members([0, 1], 0)
