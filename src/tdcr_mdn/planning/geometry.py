"""Exact closest points on triangles and segments, vectorised with numpy.

The triangle routine is Ericson's region test (Real-Time Collision Detection,
section 5.1.5): the query point's projection falls in one of the seven Voronoi
regions of the triangle (three vertices, three edges, the face), decided by
signs of dot products and of the barycentric "area" terms, so no iteration and
no square roots are needed. Every branch is evaluated on the whole batch and the
right one is picked per element, which makes it a few dozen array operations for
any number of point/triangle pairs.

Degenerate triangles (zero area: collinear or coincident vertices) have no face
region; for them the closest point is the closest of the three edges' closest
points, which is exact for any zero-area triangle.
"""

from __future__ import annotations

import numpy as np

REGION_FACE = 0
REGION_VERTEX_A = 1
REGION_VERTEX_B = 2
REGION_VERTEX_C = 3
REGION_EDGE_AB = 4
REGION_EDGE_AC = 5
REGION_EDGE_BC = 6
REGION_DEGENERATE = 7

# A triangle is degenerate when |ab x ac| <= this factor * (longest edge)^2.
_DEGENERATE_RELATIVE_AREA = 1e-12


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", u, v)


def _safe_ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den where den != 0, else 0 (the branch is then never selected)."""
    ok = den != 0
    return np.where(ok, num / np.where(ok, den, 1.0), 0.0)


def closest_points_on_segments(
    points: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> np.ndarray:
    """Closest point on each segment [start, end] to each point (broadcast).

    Args:
        points: [..., 3] query points.
        starts, ends: [..., 3] segment end points (a zero-length segment is a point).

    Returns:
        [..., 3] closest points, same units as the input.
    """
    d = ends - starts
    t = np.clip(_safe_ratio(_dot(points - starts, d), _dot(d, d)), 0.0, 1.0)
    return starts + t[..., None] * d


def closest_points_on_triangles(
    points: np.ndarray, triangles: np.ndarray, *, return_region: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Exact closest point on each triangle to each point (Ericson's region method).

    Args:
        points: [..., 3] query points.
        triangles: [..., 3, 3] triangles (vertex index second to last), broadcast
            against ``points``.
        return_region: also return the Voronoi region of each closest point
            (``REGION_*`` constants; ``REGION_DEGENERATE`` for zero-area triangles).

    Returns:
        closest: [..., 3] closest points; region: [...] int8 when asked for.

    Raises:
        ValueError: if the trailing shapes are not (3,) and (3, 3) or values are not finite.
    """
    points = np.asarray(points, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.float64)
    if points.shape[-1:] != (3,):
        raise ValueError(f"points must have shape [..., 3], got {points.shape}")
    if triangles.shape[-2:] != (3, 3):
        raise ValueError(f"triangles must have shape [..., 3, 3], got {triangles.shape}")
    if not (np.isfinite(points).all() and np.isfinite(triangles).all()):
        raise ValueError("points and triangles must be finite (found NaN or inf)")
    # Translate so the query point is the origin; this also improves rounding.
    rel = triangles - points[..., None, :]
    shape = rel.shape[:-2]
    coords = np.moveaxis(rel.reshape(-1, 9), 0, 1)  # [9, M]
    closest, region = closest_to_origin_soa(coords)
    closest = closest.T.reshape(*shape, 3) + points
    region = region.reshape(shape)
    return (closest, region) if return_region else closest


def closest_to_origin_soa(coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point to the origin on M triangles given as coordinate rows.

    Args:
        coords: ``[9, M]`` rows ``ax, ay, az, bx, by, bz, cx, cy, cz`` (contiguous rows
            make every step a fast 1-D operation).

    Returns:
        ``closest [3, M]`` and ``region [M]`` int8 (``REGION_*``).
    """
    ax, ay, az, bx, by, bz, cx, cy, cz = coords
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    # With p = 0: ap = -a, bp = -b, cp = -c.
    d1 = -(abx * ax + aby * ay + abz * az)
    d2 = -(acx * ax + acy * ay + acz * az)
    d3 = -(abx * bx + aby * by + abz * bz)
    d4 = -(acx * bx + acy * by + acz * bz)
    d5 = -(abx * cx + aby * cy + abz * cz)
    d6 = -(acx * cx + acy * cy + acz * cz)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4

    # Face region by default, then Ericson's tests overwrite in reverse priority
    # (vertex A, vertex B, edge AB, vertex C, edge AC, edge BC, face), so the first
    # matching test of his order wins.
    denom = va + vb + vc
    wb = _safe_ratio(vb, denom)
    wc = _safe_ratio(vc, denom)
    region = np.full(ax.shape, REGION_FACE, dtype=np.int8)
    e43, e56 = d4 - d3, d5 - d6
    t = _safe_ratio(e43, e43 + e56)
    _assign(region, wb, wc, (va <= 0) & (e43 >= 0) & (e56 >= 0), REGION_EDGE_BC, 1.0 - t, t)
    t = _safe_ratio(d2, d2 - d6)
    _assign(region, wb, wc, (vb <= 0) & (d2 >= 0) & (d6 <= 0), REGION_EDGE_AC, 0.0, t)
    _assign(region, wb, wc, (d6 >= 0) & (d5 <= d6), REGION_VERTEX_C, 0.0, 1.0)
    t = _safe_ratio(d1, d1 - d3)
    _assign(region, wb, wc, (vc <= 0) & (d1 >= 0) & (d3 <= 0), REGION_EDGE_AB, t, 0.0)
    _assign(region, wb, wc, (d3 >= 0) & (d4 <= d3), REGION_VERTEX_B, 1.0, 0.0)
    _assign(region, wb, wc, (d1 <= 0) & (d2 <= 0), REGION_VERTEX_A, 0.0, 0.0)
    closest = np.stack(
        [ax + wb * abx + wc * acx, ay + wb * aby + wc * acy, az + wb * abz + wc * acz]
    )

    nx, ny, nz = aby * acz - abz * acy, abz * acx - abx * acz, abx * acy - aby * acx
    bcx, bcy, bcz = cx - bx, cy - by, cz - bz
    longest = np.maximum(
        np.maximum(abx * abx + aby * aby + abz * abz, acx * acx + acy * acy + acz * acz),
        bcx * bcx + bcy * bcy + bcz * bcz,
    )
    degenerate = np.sqrt(nx * nx + ny * ny + nz * nz) <= _DEGENERATE_RELATIVE_AREA * longest
    if degenerate.any():
        a = coords[0:3, degenerate].T
        b = coords[3:6, degenerate].T
        c = coords[6:9, degenerate].T
        origin = np.zeros(3)
        cand = np.stack(
            [
                closest_points_on_segments(origin, a, b),
                closest_points_on_segments(origin, a, c),
                closest_points_on_segments(origin, b, c),
            ],
            axis=-2,
        )
        best = np.argmin(_dot(cand, cand), axis=-1)
        closest[:, degenerate] = np.take_along_axis(cand, best[:, None, None], axis=-2)[:, 0].T
        region[degenerate] = REGION_DEGENERATE
    return closest, region


def _assign(
    region: np.ndarray,
    wb: np.ndarray,
    wc: np.ndarray,
    mask: np.ndarray,
    code: int,
    value_b: float | np.ndarray,
    value_c: float | np.ndarray,
) -> None:
    """Set region code and barycentric weights of b and c where ``mask`` holds (in place)."""
    region[mask] = code
    np.copyto(wb, value_b, where=mask)
    np.copyto(wc, value_c, where=mask)
