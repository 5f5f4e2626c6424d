"""Exact closest point on a triangle against independent references."""

import numpy as np
import pytest

from tdcr_mdn.planning.geometry import (
    REGION_DEGENERATE,
    closest_points_on_segments,
    closest_points_on_triangles,
)


def _reference_closest(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Projection onto the plane if it lands inside, else the best of the three edges."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    q = p - np.dot(p - a, n) / np.dot(n, n) * n
    # Barycentric coordinates of the projection by a least-squares solve.
    m = np.stack([b - a, c - a], axis=1)
    v, w = np.linalg.lstsq(m, q - a, rcond=None)[0]
    if v >= 0 and w >= 0 and v + w <= 1:
        return q
    edges = [(a, b), (a, c), (b, c)]
    cands = [closest_points_on_segments(p, s, e) for s, e in edges]
    return min(cands, key=lambda x: np.linalg.norm(x - p))


def test_matches_reference_and_hits_every_region():
    rng = np.random.default_rng(0)
    n = 3000
    tris = rng.normal(size=(n, 3, 3))
    points = rng.normal(scale=2.0, size=(n, 3))
    closest, region = closest_points_on_triangles(points, tris, return_region=True)
    assert set(np.unique(region)) == set(range(7)), np.unique(region)
    for i in range(n):
        ref = _reference_closest(points[i], tris[i])
        np.testing.assert_allclose(closest[i], ref, atol=1e-10)


def test_no_sampled_point_is_closer():
    rng = np.random.default_rng(1)
    tris = rng.normal(size=(50, 3, 3))
    points = rng.normal(scale=2.0, size=(50, 3))
    closest = closest_points_on_triangles(points, tris)
    u = rng.random((4000, 2))
    flip = u.sum(1) > 1
    u[flip] = 1 - u[flip]
    bary = np.column_stack([1 - u.sum(1), u])  # uniform on the triangle
    samples = np.einsum("sv,nvk->nsk", bary, tris)
    d_exact = np.linalg.norm(closest - points, axis=-1)
    d_samples = np.linalg.norm(samples - points[:, None], axis=-1).min(1)
    assert np.all(d_exact <= d_samples + 1e-12)
    assert np.all(d_samples - d_exact < 0.1)  # sampling resolution
    # The closest point lies on the triangle: barycentric weights in [0, 1].
    for i in range(50):
        a, b, c = tris[i]
        vw = np.linalg.lstsq(np.stack([b - a, c - a], 1), closest[i] - a, rcond=None)[0]
        assert vw.min() >= -1e-9 and vw.sum() <= 1 + 1e-9


def test_broadcast_many_points_many_triangles():
    rng = np.random.default_rng(2)
    tris = rng.normal(size=(7, 3, 3))
    points = rng.normal(size=(5, 3))
    out = closest_points_on_triangles(points[:, None], tris[None])
    assert out.shape == (5, 7, 3)
    for i in range(5):
        for j in range(7):
            np.testing.assert_allclose(
                out[i, j], _reference_closest(points[i], tris[j]), atol=1e-10
            )


def test_degenerate_triangles_are_exact():
    p = np.array([[0.3, 1.0, 0.0], [5.0, 0.0, 0.0], [0.5, 0.0, 2.0]])
    collinear = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    point_like = np.array([[1.0, 1.0, 1.0]] * 3)
    closest, region = closest_points_on_triangles(
        p[:2], np.stack([collinear, collinear]), return_region=True
    )
    np.testing.assert_allclose(closest, [[0.3, 0.0, 0.0], [2.0, 0.0, 0.0]])
    assert np.all(region == REGION_DEGENERATE)
    np.testing.assert_allclose(closest_points_on_triangles(p[2], point_like), [1.0, 1.0, 1.0])


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="triangles must have shape"):
        closest_points_on_triangles(np.zeros(3), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        closest_points_on_triangles(np.full(3, np.nan), np.zeros((3, 3)))
