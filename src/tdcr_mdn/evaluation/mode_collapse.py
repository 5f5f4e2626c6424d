"""Mode-collapse table across the K sweep, beside the NLL.

An MDN's component k is the same output head for every input, so a component that
is dead is dead over the whole split: statistics use the mean weight of each
component over the split's configurations.

- ``min_weight``: smallest mean component weight, ``min_k mean_b w_bk``;
- ``effective_k``: ``mean_b exp(H(w_b))`` with ``H`` the entropy of configuration b's
  weights (K when the weights are uniform, 1 when one component holds everything);
- ``dead_fraction``: fraction of components whose mean weight is below
  ``dead_threshold``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.special import entr

from tdcr_mdn.evaluation._arrays import as_float64


def mode_collapse_statistics(weights: Any, *, dead_threshold: float = 0.01) -> dict[str, float]:
    """Mode-collapse statistics of mixture weights ``[B, K]`` over a split (see module doc).

    Returns:
        ``{"mode/min_weight", "mode/effective_k", "mode/dead_fraction"}`` floats.
    """
    w = as_float64(weights, "weights")
    if w.ndim != 2 or w.shape[0] == 0 or w.shape[1] == 0:
        raise ValueError(f"weights: expected shape [B, K] with B, K >= 1, got {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError("weights: must be finite and non-negative")
    sums = w.sum(axis=1)
    if np.abs(sums - 1.0).max() > 1e-4:
        raise ValueError(
            f"weights: every row must sum to 1, row {int(np.abs(sums - 1.0).argmax())} sums to "
            f"{float(sums[np.abs(sums - 1.0).argmax()])}"
        )
    if not 0 < dead_threshold < 1:
        raise ValueError(f"dead_threshold: expected a value in (0, 1), got {dead_threshold!r}")
    mean_w = w.mean(axis=0)
    return {
        "mode/min_weight": float(mean_w.min()),
        "mode/effective_k": float(np.exp(entr(w).sum(axis=1)).mean()),
        "mode/dead_fraction": float((mean_w < dead_threshold).mean()),
    }


def mode_collapse_table(
    weights_by_k: Mapping[int, Any],
    nll_by_k: Mapping[int, float],
    *,
    dead_threshold: float = 0.01,
) -> list[dict[str, float]]:
    """One row per K: ``{"n_components", "nll", "mode/min_weight", "mode/effective_k",
    "mode/dead_fraction"}``, sorted by K.

    Args:
        weights_by_k: K -> predicted weights ``[B, K]`` on the evaluated split.
        nll_by_k: K -> NLL per point on that split (nats, metres).
    """
    if set(weights_by_k) != set(nll_by_k):
        raise ValueError(
            f"weights_by_k and nll_by_k: need the same K, got {sorted(weights_by_k)} and "
            f"{sorted(nll_by_k)}"
        )
    rows = []
    for k in sorted(weights_by_k):
        w = as_float64(weights_by_k[k], f"weights_by_k[{k}]")
        if w.ndim != 2 or w.shape[1] != k:
            raise ValueError(f"weights_by_k[{k}]: expected shape [B, {k}], got {w.shape}")
        rows.append(
            {
                "n_components": int(k),
                "nll": float(nll_by_k[k]),
                **mode_collapse_statistics(w, dead_threshold=dead_threshold),
            }
        )
    return rows
