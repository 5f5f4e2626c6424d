"""Physics baselines as densities: an isotropic Gaussian tube around a predicted body.

A deterministic model (constant curvature, or the Cosserat rod without uncertainty)
predicts a backbone polyline ``[S, 3]``. It becomes a density by smearing its nodes:

    p(x) = (1 / K) sum_k N(x; c_k, sigma^2 I)

with ``c_k`` the polyline resampled at ``K`` equally spaced arc lengths, so the mass is
spread uniformly along the body. This is a ``GaussianMixture`` with K isotropic
components, so every metric (NLL, HDR coverage, shape accuracy) applies unchanged.
The tube's radius ``sigma`` is fitted by maximum likelihood on training clouds: it
absorbs the body radius, sensor noise, hysteresis and the model error together.

Node spacing must stay below about ``2 sigma`` for the sum of Gaussians to be a
smooth tube rather than a string of beads (the relative ripple is about
``2 exp(-2 pi^2 sigma^2 / h^2)``, 1.4 % at ``h = 2 sigma``); the fit checks it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial import cKDTree
from scipy.special import logsumexp

from tdcr_mdn.evaluation._arrays import (
    Clouds,
    CloudSet,
    as_backbones,
    check_positive_int,
)
from tdcr_mdn.models import GaussianMixture

_BLOCK = 2_000_000


def resample_polyline(polylines: Any, n_nodes: int) -> np.ndarray:
    """Resample polylines ``[B, S, 3]`` (or ``[S, 3]``) m at ``n_nodes`` equally spaced
    arc lengths from base to tip -> ``[B, n_nodes, 3]`` (``[n_nodes, 3]``) float64."""
    n_nodes = check_positive_int(n_nodes, "n_nodes", minimum=2)
    single = np.ndim(polylines) == 2
    poly = as_backbones(polylines[None] if single else polylines, name="polylines")
    out = np.empty((len(poly), n_nodes, 3))
    for b, line in enumerate(poly):
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
        if cum[-1] <= 0:
            raise ValueError(f"polylines[{b}]: has zero length")
        s = np.linspace(0.0, cum[-1], n_nodes)
        out[b] = np.stack([np.interp(s, cum, line[:, d]) for d in range(3)], axis=-1)
    return out[0] if single else out


def _n_nodes(backbones: np.ndarray, node_spacing: float) -> int:
    if not (isinstance(node_spacing, int | float) and node_spacing > 0):
        raise ValueError(f"node_spacing: expected a positive length in m, got {node_spacing!r}")
    lengths = np.linalg.norm(np.diff(backbones, axis=1), axis=2).sum(axis=1)
    return max(2, math.ceil(float(lengths.max()) / node_spacing) + 1)


def tube_mixture(backbones: Any, sigma: float, *, node_spacing: float = 1e-3) -> GaussianMixture:
    """The tube density around each predicted backbone as a ``GaussianMixture``.

    Args:
        backbones: predicted backbones ``[B, S, 3]`` m (base to tip).
        sigma: tube radius (isotropic standard deviation), m.
        node_spacing: arc-length spacing of the components, m (at most ``2 sigma``).

    Returns:
        float64 mixture of batch ``B`` with ``K = ceil(L_max / node_spacing) + 1``
        equally weighted components, precision factors ``I / sigma``.
    """
    if not (isinstance(sigma, int | float | np.floating) and math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma: expected a positive finite length in m, got {sigma!r}")
    if node_spacing > 2.0 * sigma:
        raise ValueError(
            f"node_spacing={node_spacing} m exceeds 2 sigma = {2 * sigma} m: the tube would be "
            "a string of beads; lower node_spacing"
        )
    poly = as_backbones(backbones)
    nodes = resample_polyline(poly, _n_nodes(poly, node_spacing))
    b, k, _ = nodes.shape
    factors = np.broadcast_to(np.eye(3) / float(sigma), (b, k, 3, 3))
    return GaussianMixture.from_numpy(np.full((b, k), 1.0 / k), nodes, factors.copy())


def tube_log_prob(nodes: np.ndarray, points: np.ndarray, sigma: float) -> np.ndarray:
    """``log p(x)`` of one tube: ``nodes [K, 3]`` m, ``points [n, 3]`` m -> ``[n]`` (per m^3)."""
    k = len(nodes)
    out = np.empty(len(points))
    chunk = max(1, _BLOCK // k)
    node_sq = (nodes**2).sum(1)
    for i0 in range(0, len(points), chunk):
        p = points[i0 : i0 + chunk]
        d2 = np.maximum((p**2).sum(1)[:, None] + node_sq[None, :] - 2.0 * p @ nodes.T, 0.0)
        out[i0 : i0 + chunk] = logsumexp(-0.5 * d2 / sigma**2, axis=1)
    return out - math.log(k) - 1.5 * math.log(2.0 * math.pi * sigma**2)


@dataclass(frozen=True)
class TubeFit:
    """Maximum-likelihood tube radius.

    Attributes:
        sigma: fitted radius, m.
        nll: mean NLL per point of the fitting points at ``sigma`` (nats, metres).
        n_points: points used in the fit.
        node_spacing: arc-length spacing of the tube's components, m.
    """

    sigma: float
    nll: float
    n_points: int
    node_spacing: float


def fit_tube_sigma(
    backbones: Any,
    x: Clouds,
    *,
    mask: Any = None,
    node_spacing: float = 1e-3,
    max_points_per_configuration: int = 1000,
    bounds: tuple[float, float] = (1e-4, 0.05),
    seed: int = 0,
) -> TubeFit:
    """Fit the tube radius ``sigma`` by maximum likelihood on training clouds.

    Args:
        backbones: predicted backbones of the training configurations ``[B, S, 3]`` m.
        x: their captured clouds, ``[B, N, 3]`` m with ``mask``, or a list of ``[n_i, 3]``.
        node_spacing: as ``tube_mixture``.
        max_points_per_configuration: a seeded subsample per cloud bounds the cost.
        bounds: search interval for sigma, m; a fit on a bound is an error.
        seed: seeds the subsample.
    """
    poly = as_backbones(backbones)
    clouds = CloudSet(x, mask)
    if len(clouds) != len(poly):
        raise ValueError(f"x: has {len(clouds)} configurations but backbones has {len(poly)}")
    cap = check_positive_int(max_points_per_configuration, "max_points_per_configuration")
    lo, hi = (float(v) for v in bounds)
    if not 0 < lo < hi:
        raise ValueError(f"bounds: expected 0 < low < high in m, got {bounds!r}")
    nodes = resample_polyline(poly, _n_nodes(poly, node_spacing))
    k = nodes.shape[1]
    rng = np.random.default_rng(seed)
    used = [c if len(c) <= cap else c[rng.choice(len(c), size=cap, replace=False)] for c in clouds]
    n_points = sum(len(c) for c in used)
    trees = [cKDTree(n) for n in nodes]
    n_near = min(k, 48)
    while True:
        # Only the nearest n_near nodes of each point enter the likelihood; the check
        # below bounds what the others could add and widens the set if it matters.
        nearest = [
            tree.query(c, k=n_near)[0].reshape(len(c), n_near) ** 2
            for tree, c in zip(trees, used, strict=True)
        ]
        d2_min = np.concatenate([d[:, 0] for d in nearest])
        d2_rel = np.concatenate([d - d[:, :1] for d in nearest]).astype(np.float32)

        def mean_nll(log_sigma: float, d2_min=d2_min, d2_rel=d2_rel) -> float:
            inv = 0.5 * math.exp(-2.0 * log_sigma)
            log_p = -inv * d2_min + logsumexp(-inv * d2_rel.astype(np.float64), axis=1)
            return float(
                -log_p.mean() + math.log(k) + 3.0 * log_sigma + 1.5 * math.log(2 * math.pi)
            )

        result = minimize_scalar(
            mean_nll, bounds=(math.log(lo), math.log(hi)), method="bounded", options={"xatol": 1e-5}
        )
        if n_near == k:
            break
        # relative mass of the omitted nodes, at most (k - n_near) exp(-gap / (2 sigma^2))
        gap = float(d2_rel[:, -1].min())
        if gap * 0.5 * math.exp(-2.0 * float(result.x)) > math.log((k - n_near) / 1e-9):
            break
        n_near = min(k, 2 * n_near)
    sigma = math.exp(float(result.x))
    if not (lo * 1.001 < sigma < hi / 1.001):
        raise ValueError(
            f"fit_tube_sigma: the fitted sigma {sigma:.3g} m lies on the search bound "
            f"{bounds}; widen bounds (are the backbones and clouds in the same frame and unit?)"
        )
    if node_spacing > 2.0 * sigma:
        raise ValueError(
            f"fit_tube_sigma: fitted sigma {sigma:.3g} m is below node_spacing / 2 = "
            f"{node_spacing / 2:.3g} m; refit with a smaller node_spacing"
        )
    return TubeFit(sigma=sigma, nll=float(result.fun), n_points=n_points, node_spacing=node_spacing)
