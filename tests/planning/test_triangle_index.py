"""The point bound's prefilter never drops a triangle a component can reach."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.geometry import closest_to_origin_soa
from tdcr_mdn.planning.triangle_index import (
    clusters,
    ellipsoid_half_widths,
    near_triangles,
    triangle_index,
)


def _factors(rng: np.random.Generator, n: int, scale: tuple[float, float]) -> np.ndarray:
    """Upper-triangular precision factors of random elongated covariances."""
    out = []
    for _ in range(n):
        r = Rotation.random(random_state=rng).as_matrix()
        cov = r @ np.diag(rng.uniform(*scale, 3) ** 2) @ r.T
        out.append(np.linalg.cholesky(np.linalg.inv(cov)).T)
    return np.array(out)


def _whitened_distances(tri: np.ndarray, mu: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Exact whitened distance ``[R, F]`` of every triangle to every component."""
    y = np.einsum("rij,rfvj->rfvi", u, tri[None] - mu[:, None, None])  # [R, F, 3, 3]
    coords = np.ascontiguousarray(y.reshape(-1, 9).T)
    q, _ = closest_to_origin_soa(coords)
    return np.linalg.norm(q, axis=0).reshape(len(mu), len(tri))


@pytest.mark.parametrize("size", [1, 3, 8, 50])
def test_clusters_partition_the_triangles(size: int) -> None:
    points = np.random.default_rng(size).uniform(size=(203, 3))
    parts = clusters(points, size)
    assert all(1 <= len(p) <= size for p in parts)
    assert np.array_equal(np.sort(np.concatenate(parts)), np.arange(203))


def test_box_half_widths_are_the_covariance_diagonal() -> None:
    u = _factors(np.random.default_rng(0), 20, (0.001, 0.05))
    cov = np.linalg.inv(np.einsum("rji,rjk->rik", u, u))  # (U^T U)^-1
    want = 3.0 * np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    np.testing.assert_allclose(ellipsoid_half_widths(u, 3.0), want, rtol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_every_triangle_within_the_cutoff_is_kept(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # small triangles (up to 1 cm) scattered through a 20 cm box
    centres = np.repeat(rng.uniform(-0.1, 0.1, (400, 3)), 3, axis=0)
    vertices = centres + rng.uniform(-0.005, 0.005, (1200, 3))
    soup = trimesh.Trimesh(vertices, np.arange(1200).reshape(400, 3), process=False)
    env = Environment(soup, free_space="soup")
    mu = rng.uniform(-0.08, 0.08, (30, 3))
    u = _factors(rng, 30, (0.001, 0.01 * (seed + 1)))
    cutoff = 4.0
    exact = _whitened_distances(env.triangles, mu, u) <= cutoff
    row, tri = near_triangles(mu, u, triangle_index(env), cutoff)
    kept = np.zeros_like(exact)
    kept[row, tri] = True
    assert exact.sum() > 10  # the case is not empty
    assert not (exact & ~kept).any(), "the prefilter dropped a reachable triangle"
    assert len(row) == kept.sum(), "a pair is listed twice"
    assert kept.sum() < kept.size / 2  # and it does filter
