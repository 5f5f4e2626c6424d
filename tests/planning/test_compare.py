"""The paired comparison of two optimisers against scipy's Wilcoxon test and by hand."""

import numpy as np
import pytest
from scipy.stats import wilcoxon

from tdcr_mdn.planning.compare import paired_comparison


def test_the_test_is_scipys_on_the_untied_pairs_and_the_effect_sizes_are_by_hand():
    rng = np.random.default_rng(0)
    b = rng.uniform(0.0, 0.2, 40)
    a = b - rng.normal(0.01, 0.02, 40)
    a[:6] = b[:6]  # ties: dropped from the test, counted
    out = paired_comparison(a, b)
    untied = a != b
    reference = wilcoxon(a[untied], b[untied])
    assert out["p_value"] == pytest.approx(reference.pvalue)
    assert out["statistic"] == pytest.approx(reference.statistic)
    assert (out["n_pairs"], out["ties"]) == (40, 6)
    assert out["a_lower"] == int((a < b).sum()) and out["b_lower"] == int((a > b).sum())
    d = (a - b)[untied]
    ranks = np.argsort(np.argsort(np.abs(d))) + 1.0  # no tied magnitudes here
    r_minus, r_plus = ranks[d < 0].sum(), ranks[d > 0].sum()
    assert out["rank_biserial"] == pytest.approx((r_minus - r_plus) / (r_minus + r_plus))
    assert out["median_difference"] == pytest.approx(np.median(a - b))
    assert out["mean_difference"] == pytest.approx(np.mean(a - b))


def test_one_sided_extremes_and_no_information():
    a, b = np.arange(10.0), np.arange(10.0) + 1.0
    out = paired_comparison(a, b)
    assert out["rank_biserial"] == 1.0 and out["a_lower"] == 10 and out["p_value"] < 0.01
    assert paired_comparison(b, a)["rank_biserial"] == -1.0
    same = paired_comparison(a, a)
    assert same["ties"] == 10 and same["p_value"] is None and same["rank_biserial"] is None
    assert same["median_difference"] == 0.0


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="3 and 2 values are not pairs"):
        paired_comparison([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="must be finite"):
        paired_comparison([1.0, np.nan], [1.0, 2.0])
