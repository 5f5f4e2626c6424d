"""Calibration by highest-density-region (HDR) coverage.

For a density p and a level a in (0, 1), the a-HDR is {x : p(x) >= t_a} with t_a the
largest threshold for which the region holds probability a, i.e.
``P_{X~p}(p(X) >= t_a) = a``. So ``log t_a`` is the (1 - a)-quantile of ``log p(X)``
for ``X ~ p``, estimated here from samples of the mixture itself. If the captured
points really come from p, a fraction a of them falls inside the a-HDR:

- coverage above the level: the mixture is too broad (under-confident);
- coverage below the level: the mixture is too narrow or misplaced (over-confident).

The MC error of the threshold is about sqrt(a (1 - a) / n_samples) in coverage per
configuration, and it averages down over the configurations of a split.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tdcr_mdn.evaluation._arrays import (
    Clouds,
    CloudSet,
    as_float64,
    check_mixture,
    check_positive_int,
    cloud_log_prob,
    make_generator,
    mixture_log_prob,
)
from tdcr_mdn.models import GaussianMixture

DEFAULT_LEVELS: np.ndarray = np.round(np.arange(1, 20) * 0.05, 2)
"""``[19]`` levels 0.05, 0.10, ..., 0.95."""


def check_levels(levels: Any) -> np.ndarray:
    """``levels`` as a 1-D float64 array strictly inside (0, 1); otherwise ValueError."""
    arr = as_float64(levels, "levels")
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"levels: expected a non-empty 1-D array [L], got shape {arr.shape}")
    bad = ~((arr > 0.0) & (arr < 1.0))
    if bad.any():
        raise ValueError(
            f"levels: every level must lie strictly inside (0, 1), got {arr[bad].tolist()}"
        )
    return arr


def hdr_thresholds(
    gmm: GaussianMixture, levels: Any, *, n_samples: int = 4096, seed: int = 0
) -> np.ndarray:
    """Log-density thresholds ``log t_a`` of every mixture's a-HDR.

    Args:
        gmm: batch of ``B`` mixtures (metres).
        levels: ``[L]`` probabilities in (0, 1).
        n_samples: samples per mixture for the quantile estimate.
        seed: seed of the sampler (same seed, same thresholds).

    Returns:
        ``[B, L]`` float64, log density per m^3.
    """
    levels = check_levels(levels)
    n_samples = check_positive_int(n_samples, "n_samples", minimum=2)
    gmm = check_mixture(gmm)
    samples = gmm.sample(n_samples, generator=make_generator(seed)).numpy()
    log_p = mixture_log_prob(gmm, samples)  # [B, M]
    return np.quantile(log_p, 1.0 - levels, axis=1).T


def hdr_inside_counts(
    gmm: GaussianMixture,
    x: Clouds,
    levels: Any,
    *,
    mask: Any = None,
    n_samples: int = 4096,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Points of each configuration inside each level's HDR.

    Returns:
        ``(inside [B, L] int64, n_points [B] int64)``.
    """
    levels = check_levels(levels)
    gmm = check_mixture(gmm)
    clouds = CloudSet(x, mask, batch_size=gmm.batch_size)
    thresholds = hdr_thresholds(gmm, levels, n_samples=n_samples, seed=seed)  # [B, L]
    inside = np.empty((len(clouds), len(levels)), dtype=np.int64)
    for b, cloud in enumerate(clouds):
        log_p = cloud_log_prob(gmm[b], cloud)
        inside[b] = (log_p[:, None] >= thresholds[b]).sum(axis=0)
    return inside, clouds.sizes.copy()


def hdr_coverage(
    gmm: GaussianMixture,
    x: Clouds,
    levels: Any,
    *,
    mask: Any = None,
    n_samples: int = 4096,
    seed: int = 0,
) -> np.ndarray:
    """Fraction of captured points inside each level's highest-density region.

    Args:
        gmm: batch of ``B`` mixtures (metres).
        x: points ``[B, N, 3]`` m (optional ``mask [B, N]`` for padded clouds), or a list
            of ``B`` arrays ``[n_i, 3]`` m.
        levels: ``[L]`` probabilities strictly inside (0, 1).
        mask: boolean ``[B, N]``, True for real points.
        n_samples: samples per mixture used to estimate each HDR threshold.
        seed: sampler seed.

    Returns:
        ``[L]`` float64 coverage, pooled over all points of all configurations.
    """
    inside, n_points = hdr_inside_counts(gmm, x, levels, mask=mask, n_samples=n_samples, seed=seed)
    return inside.sum(axis=0) / n_points.sum()


def hdr_coverage_per_configuration(
    gmm: GaussianMixture,
    x: Clouds,
    levels: Any,
    *,
    mask: Any = None,
    n_samples: int = 4096,
    seed: int = 0,
) -> np.ndarray:
    """Like ``hdr_coverage`` but per configuration: ``-> [B, L]`` float64."""
    inside, n_points = hdr_inside_counts(gmm, x, levels, mask=mask, n_samples=n_samples, seed=seed)
    return inside / n_points[:, None]


def calibration_error(coverage: Any, levels: Any) -> np.ndarray | float:
    """Mean absolute difference between coverage and levels over the levels.

    Args:
        coverage: ``[L]`` or ``[B, L]`` fractions in [0, 1].
        levels: ``[L]``.

    Returns:
        a float for ``[L]`` input, ``[B]`` float64 for ``[B, L]``.
    """
    levels = check_levels(levels)
    cov = as_float64(coverage, "coverage")
    if cov.ndim not in (1, 2) or cov.shape[-1] != len(levels):
        raise ValueError(
            f"coverage: expected shape [L={len(levels)}] or [B, L={len(levels)}], got {cov.shape}"
        )
    if not np.isfinite(cov).all() or (cov < 0).any() or (cov > 1).any():
        raise ValueError("coverage: every entry must be a fraction in [0, 1]")
    err = np.abs(cov - levels).mean(axis=-1)
    return float(err) if cov.ndim == 1 else err
