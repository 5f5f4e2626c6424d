"""Which triangles of an environment a Gaussian component can reach: the point bound's
prefilter (:mod:`tdcr_mdn.planning.bound`, module docstring, "Prefilter").

The triangles are grouped once per environment into spatial clusters of at most
:data:`CLUSTER_SIZE` (a balanced k-d partition of their centroids), and runs of
:data:`GROUP_SIZE` consecutive clusters into groups, each with the axis-aligned bounding
box of its triangles. For a component with mean ``mu`` and upper-triangular precision
factor ``U`` (covariance ``Sigma = U^-1 U^-T``), the points at whitened distance
``|U (x - mu)| <= c`` form an ellipsoid inside the box ``mu +- c sqrt(diag Sigma)``. A
group, then a cluster, whose box misses it is skipped whole; in the others, a triangle
whose own box misses it is skipped, and so is one whose bounding sphere (centroid ``g``,
radius ``rho``) is too far in whitened terms: every point of it has

    |U (x - mu)| >= |U (g - mu)| - |U|_2 |x - g| >= |U (g - mu)| - |U|_2 rho.

The result is a superset of the triangles within ``c``: exact distances decide
afterwards, so the prefilter never changes the bound. All of it is array arithmetic over
the components and clusters at once (no per-component query).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tdcr_mdn.planning.environment import Environment

CLUSTER_SIZE = 8  # triangles per cluster, at most (fastest for the cavity: 4 to 64 tried)
GROUP_SIZE = 16  # clusters per group: consecutive leaves of the k-d partition


@dataclass
class TriangleIndex:
    """Per-environment geometry, built once and cached on the environment."""

    coords: np.ndarray  # [9, F] triangle coordinates as rows (ax, ay, az, bx, ..., cz)
    centroids: np.ndarray  # [3, F]
    radii: np.ndarray  # [F] largest centroid-to-vertex distance
    low: np.ndarray  # [3, F] triangle boxes
    high: np.ndarray  # [3, F]
    members: np.ndarray  # [F] triangle ids, cluster by cluster
    offsets: np.ndarray  # [G + 1] cluster g holds members[offsets[g]:offsets[g + 1]]
    cluster_low: np.ndarray  # [3, G] cluster boxes
    cluster_high: np.ndarray  # [3, G]
    group_low: np.ndarray  # [3, S] boxes of runs of GROUP_SIZE consecutive clusters
    group_high: np.ndarray  # [3, S]


def clusters(centroids: np.ndarray, size: int = CLUSTER_SIZE) -> list[np.ndarray]:
    """Ids of ``centroids [F, 3]`` split at the median of the widest axis until each part
    holds at most ``size`` (a balanced k-d partition; every id in exactly one part)."""
    if size < 1:
        raise ValueError(f"size={size!r}: must be >= 1")
    parts, stack = [], [np.arange(len(centroids))]
    while stack:
        ids = stack.pop()
        if len(ids) <= size:
            parts.append(ids)
            continue
        points = centroids[ids]
        axis = int(np.ptp(points, axis=0).argmax())
        order = ids[np.argsort(points[:, axis], kind="stable")]
        stack += [order[: len(ids) // 2], order[len(ids) // 2 :]]
    return parts


def triangle_index(env: Environment) -> TriangleIndex:
    """The environment's :class:`TriangleIndex` (built on first use, then cached)."""
    cached = env.__dict__.get("_bound_index")
    if cached is None:
        tri = env.triangles
        centroids = tri.mean(axis=1)
        radii = np.linalg.norm(tri - centroids[:, None], axis=-1).max(axis=1)
        parts = clusters(centroids)
        low, high = tri.min(axis=1), tri.max(axis=1)
        cluster_low = np.stack([low[ids].min(axis=0) for ids in parts], axis=1)
        cluster_high = np.stack([high[ids].max(axis=0) for ids in parts], axis=1)
        starts = np.arange(0, len(parts), GROUP_SIZE)
        cached = TriangleIndex(
            coords=np.ascontiguousarray(tri.reshape(-1, 9).T),
            centroids=np.ascontiguousarray(centroids.T),
            radii=radii,
            low=np.ascontiguousarray(low.T),
            high=np.ascontiguousarray(high.T),
            members=np.concatenate(parts),
            offsets=np.concatenate([[0], np.cumsum([len(ids) for ids in parts])]),
            cluster_low=cluster_low,
            cluster_high=cluster_high,
            group_low=np.minimum.reduceat(cluster_low, starts, axis=1),
            group_high=np.maximum.reduceat(cluster_high, starts, axis=1),
        )
        env.__dict__["_bound_index"] = cached
    return cached


def _whitened_norm(u: tuple[np.ndarray, ...], d: tuple[np.ndarray, ...]) -> np.ndarray:
    """``|U d|`` for upper-triangular ``U`` given by its entries ``(u00, u01, u02, u11,
    u12, u22)``, broadcast against the offsets ``d = (d0, d1, d2)``."""
    u00, u01, u02, u11, u12, u22 = u
    y0 = u00 * d[0] + u01 * d[1] + u02 * d[2]
    y1 = u11 * d[1] + u12 * d[2]
    y2 = u22 * d[2]
    return np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)


def ellipsoid_half_widths(u: np.ndarray, cutoff: float) -> np.ndarray:
    """``cutoff * sqrt(diag Sigma) [R, 3]`` for upper-triangular ``u [R, 3, 3]``
    (``Sigma = U^-1 U^-T``, the inverse written out): the half widths of the box around
    the ellipsoid ``|U (x - mu)| <= cutoff``."""
    u00, u01, u02 = u[:, 0, 0], u[:, 0, 1], u[:, 0, 2]
    u11, u12, u22 = u[:, 1, 1], u[:, 1, 2], u[:, 2, 2]
    i01 = -u01 / (u00 * u11)
    i12 = -u12 / (u11 * u22)
    i02 = (u01 * u12 - u02 * u11) / (u00 * u11 * u22)
    var = np.stack([1 / u00**2 + i01**2 + i02**2, 1 / u11**2 + i12**2, 1 / u22**2], axis=1)
    return cutoff * np.sqrt(var)


def _expand(row: np.ndarray, first: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each pair ``(row[i], first[i])`` as the pairs ``(row[i], first[i] + j)`` for
    ``j < sizes[i]``."""
    row_id = np.repeat(row, sizes)
    at = np.repeat(first - (np.cumsum(sizes) - sizes), sizes) + np.arange(len(row_id))
    return row_id, at


def _meeting(
    row: np.ndarray,
    item: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    item_low: np.ndarray,
    item_high: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs whose item box (``item_low/high [3, N]``) meets the row's box
    (``lo/hi [3, R]``)."""
    keep = ((item_low[:, item] <= hi[:, row]) & (item_high[:, item] >= lo[:, row])).all(0)
    return row[keep], item[keep]


def near_triangles(
    mu: np.ndarray, u: np.ndarray, index: TriangleIndex, cutoff: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(row_id, tri_id)``: the pairs of component ``r`` (``mu [R, 3]``, upper-triangular
    ``u [R, 3, 3]``) and triangle whose whitened distance may be ``<= cutoff`` (a
    superset of those that are; module docstring)."""
    half = ellipsoid_half_widths(u, cutoff)
    lo, hi = (mu - half).T, (mu + half).T  # [3, R]
    # groups of clusters, then their clusters, then their triangles: boxes that meet
    meets = (index.group_low[:, None] <= hi[:, :, None]) & (
        index.group_high[:, None] >= lo[:, :, None]
    )
    row, group = np.nonzero(meets.all(0))
    n_clusters = index.cluster_low.shape[1]
    sizes = np.minimum(GROUP_SIZE, n_clusters - group * GROUP_SIZE)
    row, cluster = _expand(row, group * GROUP_SIZE, sizes)
    row, cluster = _meeting(row, cluster, lo, hi, index.cluster_low, index.cluster_high)
    starts = index.offsets[cluster]
    row_id, at = _expand(row, starts, index.offsets[cluster + 1] - starts)
    row_id, tri_id = _meeting(row_id, index.members[at], lo, hi, index.low, index.high)
    spectral = np.linalg.svd(u, compute_uv=False)[:, 0]  # |U|_2
    entries = (u[:, 0, 0], u[:, 0, 1], u[:, 0, 2], u[:, 1, 1], u[:, 1, 2], u[:, 2, 2])
    paired = tuple(e[row_id] for e in entries)
    offsets = tuple(index.centroids[i, tri_id] - mu[row_id, i] for i in range(3))
    lower = _whitened_norm(paired, offsets) - spectral[row_id] * index.radii[tri_id]
    near = lower <= cutoff
    return row_id[near], tri_id[near]
