"""Mode-collapse table across the K sweep, beside the NLL.

The statistics are those logged during training (``tdcr_mdn.models.collapse``), so
the table matches ``val/mode/*`` of the sweep: an MDN's component k is the same
output head for every input, so they use ``mean_weights [K]``, each component's
weight averaged over the split's configurations:

- ``min_weight``: ``min_k mean_weights[k]``;
- ``effective_k``: ``exp(H(mean_weights))`` (K for equal use, 1 for one component);
- ``dead_fraction``: fraction of components with mean weight below ``dead_weight``;
- ``effective_k_per_config``: ``mean_b exp(H(w_b))``, how many components a single
  configuration uses (low while ``effective_k`` is high: components specialise).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from scipy.special import entr

from tdcr_mdn.evaluation._arrays import as_float64
from tdcr_mdn.models.collapse import collapse_metrics


def mode_collapse_statistics(weights: Any, *, dead_weight: float = 0.01) -> dict[str, float]:
    """Mode-collapse statistics of mixture weights ``[B, K]`` over a split.

    Returns:
        ``{"mode/min_weight", "mode/effective_k", "mode/dead_fraction",
        "mode/effective_k_per_config"}`` floats (see the module docstring).
    """
    w = as_float64(weights, "weights")
    if w.ndim != 2 or w.shape[0] == 0 or w.shape[1] == 0:
        raise ValueError(f"weights: expected shape [B, K] with B, K >= 1, got {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError("weights: must be finite and non-negative")
    off = np.abs(w.sum(axis=1) - 1.0)
    if off.max() > 1e-4:
        row = int(off.argmax())
        raise ValueError(f"weights: every row must sum to 1, row {row} sums to {w[row].sum()}")
    if not (isinstance(dead_weight, int | float) and 0 < dead_weight < 1):
        raise ValueError(f"dead_weight: expected a value in (0, 1), got {dead_weight!r}")
    stats = collapse_metrics(torch.from_numpy(w.mean(axis=0)), float(dead_weight))
    return {
        "mode/min_weight": stats["min_weight"],
        "mode/effective_k": stats["effective_k"],
        "mode/dead_fraction": stats["dead_fraction"],
        "mode/effective_k_per_config": float(np.exp(entr(w).sum(axis=1)).mean()),
    }


def mode_collapse_table(
    weights_by_k: Mapping[int, Any],
    nll_by_k: Mapping[int, float],
    *,
    dead_weight: float = 0.01,
) -> list[dict[str, float]]:
    """One row per K, sorted by K: ``{"n_components", "nll", "mode/min_weight",
    "mode/effective_k", "mode/dead_fraction", "mode/effective_k_per_config"}``.

    Args:
        weights_by_k: K -> predicted weights ``[B, K]`` on the evaluated split.
        nll_by_k: K -> NLL per point on that split (nats, metres).
        dead_weight: mean weight below which a component counts as dead.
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
        nll = float(nll_by_k[k])
        if not math.isfinite(nll):
            raise ValueError(f"nll_by_k[{k}]: expected a finite NLL, got {nll}")
        rows.append(
            {
                "n_components": int(k),
                "nll": nll,
                **mode_collapse_statistics(w, dead_weight=dead_weight),
            }
        )
    return rows
