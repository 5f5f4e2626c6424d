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
    a = triangles[..., 0, :] - points
    b = triangles[..., 1, :] - points
    c = triangles[..., 2, :] - points
    closest, region = _closest_to_origin(a, b, c)
    closest = closest + points
    return (closest, region) if return_region else closest


def _closest_to_origin(
    a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest point to the origin on triangles (a, b, c), each [..., 3]; with region codes."""
    a, b, c = np.broadcast_arrays(a, b, c)
    ab = b - a
    ac = c - a
    # With p = 0: ap = -a, bp = -b, cp = -c.
    d1 = -_dot(ab, a)
    d2 = -_dot(ac, a)
    d3 = -_dot(ab, b)
    d4 = -_dot(ac, b)
    d5 = -_dot(ab, c)
    d6 = -_dot(ac, c)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4

    in_a = (d1 <= 0) & (d2 <= 0)
    in_b = (d3 >= 0) & (d4 <= d3)
    in_c = (d6 >= 0) & (d5 <= d6)
    in_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    in_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    in_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)

    t_ab = _safe_ratio(d1, d1 - d3)
    t_ac = _safe_ratio(d2, d2 - d6)
    t_bc = _safe_ratio(d4 - d3, (d4 - d3) + (d5 - d6))
    denom = va + vb + vc
    v = _safe_ratio(vb, denom)
    w = _safe_ratio(vc, denom)

    # Ericson's order of tests: vertex A, vertex B, edge AB, vertex C, edge AC, edge BC, face.
    conditions = [in_a, in_b, in_ab, in_c, in_ac, in_bc]
    region = np.select(
        conditions,
        [
            REGION_VERTEX_A,
            REGION_VERTEX_B,
            REGION_EDGE_AB,
            REGION_VERTEX_C,
            REGION_EDGE_AC,
            REGION_EDGE_BC,
        ],
        default=REGION_FACE,
    ).astype(np.int8)
    # Barycentric weights (of b and of c) per region, then one combination.
    wb = np.select(conditions, [0.0, 1.0, t_ab, 0.0, 0.0, 1.0 - t_bc], default=v)
    wc = np.select(conditions, [0.0, 0.0, 0.0, 1.0, t_ac, t_bc], default=w)
    closest = a + wb[..., None] * ab + wc[..., None] * ac

    cross = np.cross(ab, ac)
    longest = np.maximum(np.maximum(_dot(ab, ab), _dot(ac, ac)), _dot(c - b, c - b))
    degenerate = np.sqrt(_dot(cross, cross)) <= _DEGENERATE_RELATIVE_AREA * longest
    if degenerate.any():
        origin = np.zeros(3)
        cand = np.stack(
            [
                closest_points_on_segments(origin, a[degenerate], b[degenerate]),
                closest_points_on_segments(origin, a[degenerate], c[degenerate]),
                closest_points_on_segments(origin, b[degenerate], c[degenerate]),
            ],
            axis=-2,
        )
        best = np.argmin(_dot(cand, cand), axis=-1)
        closest[degenerate] = np.take_along_axis(cand, best[:, None, None], axis=-2)[:, 0]
        region[degenerate] = REGION_DEGENERATE
    return closest, region
