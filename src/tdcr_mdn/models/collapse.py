"""Mode-collapse statistics of a mixture model over a data split.

Mode collapse is a component's weight going to zero for every input: the model then
uses fewer components than it has. Computed from ``mean_weights [K]``, the mixture
weights averaged over all configurations of a split:

    min_weight       min_k mean_weights[k]
    effective_k      exp(H(mean_weights)), H the entropy in nats; K for equal use, 1 for one
    dead_fraction    fraction of components with mean weight below ``dead_weight``
    weight_kNN       mean weight of component NN (1-based)
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def collapse_metrics(mean_weights: Tensor, dead_weight: float) -> dict[str, float]:
    """Collapse statistics of ``mean_weights [K]`` (non-negative, sum 1)."""
    w = torch.as_tensor(mean_weights, dtype=torch.float64).reshape(-1)
    if w.numel() < 1 or not bool(torch.isfinite(w).all()) or bool((w < 0).any()):
        raise ValueError(f"mean_weights: need K >= 1 finite non-negative values, got {w.tolist()}")
    w = w / w.sum()
    entropy = float(-(w * torch.log(w.clamp_min(1e-300))).sum())
    out = {
        "min_weight": float(w.min()),
        "effective_k": math.exp(entropy),
        "dead_fraction": float((w < dead_weight).double().mean()),
    }
    out.update({f"weight_k{i + 1:02d}": float(v) for i, v in enumerate(w)})
    return out


def is_collapsed(metrics: dict[str, float], prefix: str = "val/mode/") -> bool:
    """A model is collapsed when any component is dead on that split."""
    return float(metrics[f"{prefix}dead_fraction"]) > 0.0
