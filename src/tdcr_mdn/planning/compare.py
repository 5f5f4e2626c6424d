"""Paired comparison of two optimisers: a Wilcoxon signed-rank test with effect sizes.

Two methods run on the same tasks with the same seeds from the same initial trajectories
give pairs ``(a_i, b_i)`` of a final objective (lower is better). :func:`paired_comparison`
reports how often each is lower, the two-sided Wilcoxon signed-rank test of the paired
differences (``scipy.stats.wilcoxon``, zero differences dropped: ties say nothing about
which is better, and are counted), and two effect sizes: the matched-pairs rank-biserial
correlation (``(R- - R+) / (R- + R+)`` over the ranks of the non-zero ``|a - b|``: +1 when
``a`` is lower in every untied pair, -1 when ``b`` is) and the median paired difference.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import rankdata, wilcoxon


def paired_comparison(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Compare paired final objectives ``a`` and ``b`` (``[n]`` each; lower is better).

    Returns:
        ``n_pairs``, ``a_lower``, ``b_lower``, ``ties``, ``statistic`` and ``p_value`` of
        the two-sided Wilcoxon test (None with no untied pair), ``rank_biserial`` (None
        likewise), ``median_difference`` and ``mean_difference`` (``a - b``).
    """
    x = np.asarray(a, dtype=np.float64).reshape(-1)
    y = np.asarray(b, dtype=np.float64).reshape(-1)
    if x.shape != y.shape:
        raise ValueError(f"paired_comparison: {x.size} and {y.size} values are not pairs")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("paired_comparison: values must be finite")
    d = x - y
    untied = d != 0
    out: dict[str, Any] = {
        "n_pairs": int(d.size),
        "a_lower": int((d < 0).sum()),
        "b_lower": int((d > 0).sum()),
        "ties": int((~untied).sum()),
        "statistic": None,
        "p_value": None,
        "rank_biserial": None,
        "median_difference": float(np.median(d)) if d.size else None,
        "mean_difference": float(d.mean()) if d.size else None,
    }
    if untied.any():
        test = wilcoxon(x[untied], y[untied], zero_method="wilcox", alternative="two-sided")
        ranks = rankdata(np.abs(d[untied]))
        r_plus, r_minus = ranks[d[untied] > 0].sum(), ranks[d[untied] < 0].sum()
        out.update(
            statistic=float(test.statistic),
            p_value=float(test.pvalue),
            rank_biserial=float((r_minus - r_plus) / (r_minus + r_plus)),
        )
    return out
