"""Shape accuracy: set distances against brute force, centreline errors on known shapes."""

from __future__ import annotations

import numpy as np
import pytest

from tdcr_mdn.evaluation import (
    binned_centreline,
    chamfer_distance,
    energy_distance,
    point_at_arc_length,
    project_onto_polyline,
    shape_accuracy,
    shape_error,
    tube_mixture,
)


def _brute_chamfer(a, b):
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    return 0.5 * (d.min(1).mean() + d.min(0).mean())


def _brute_energy(a, b):
    def mean_dist(p, q):
        return np.mean([np.linalg.norm(pi - qj) for pi in p for qj in q])

    return 2 * mean_dist(a, b) - mean_dist(a, a) - mean_dist(b, b)


def _arc(length=0.2, radius=0.15, n=41):
    """Planar circular arc from the origin along +z, bending towards +x."""
    phi = np.linspace(0.0, length / radius, n)
    return np.stack([radius * (1 - np.cos(phi)), np.zeros(n), radius * np.sin(phi)], -1)


def _ring_points(backbone, radius, n, rng):
    """Points on a full tube of ``radius`` around the backbone, uniform in arc length."""
    seg = np.linalg.norm(np.diff(backbone, axis=0), axis=1)
    s = rng.uniform(0, seg.sum(), n)
    centre = point_at_arc_length(backbone, s)
    tangent = point_at_arc_length(backbone, np.minimum(s + 1e-4, seg.sum())) - point_at_arc_length(
        backbone, np.maximum(s - 1e-4, 0)
    )
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.array([0.0, 1.0, 0.0])  # the arc's plane normal
    binormal = np.cross(tangent, normal)
    theta = rng.uniform(0, 2 * np.pi, n)
    return centre + radius * (np.cos(theta)[:, None] * normal + np.sin(theta)[:, None] * binormal)


def test_set_distances_zero_for_identical_sets():
    a = np.random.default_rng(0).normal(size=(40, 3))
    assert chamfer_distance(a, a) == 0.0
    assert energy_distance(a, a) == pytest.approx(0.0, abs=1e-12)


def test_set_distances_match_brute_force():
    rng = np.random.default_rng(1)
    for n, m in [(7, 7), (13, 5), (30, 21)]:
        a = rng.normal(size=(n, 3))
        b = rng.normal(loc=0.3, size=(m, 3))
        assert chamfer_distance(a, b) == pytest.approx(_brute_chamfer(a, b), rel=1e-12)
        assert chamfer_distance(a, b) == pytest.approx(chamfer_distance(b, a), rel=1e-12)
        assert energy_distance(a, b) == pytest.approx(_brute_energy(a, b), rel=1e-10)
        assert energy_distance(a, b) > 0


def test_projection_onto_polyline_is_exact():
    line = np.array([[0.0, 0, 0], [0, 0, 0.1], [0.1, 0, 0.1]])  # an L of two 0.1 m segments
    pts = np.array([[0.01, 0.02, 0.05], [0.05, -0.01, 0.12], [0.3, 0, 0.1], [0, 0, -1.0]])
    arc, closest = project_onto_polyline(pts, line)
    np.testing.assert_allclose(arc, [0.05, 0.15, 0.2, 0.0])
    np.testing.assert_allclose(closest, [[0, 0, 0.05], [0.05, 0, 0.1], [0.1, 0, 0.1], [0, 0, 0]])
    np.testing.assert_allclose(point_at_arc_length(line, [0.05, 0.15]), closest[:2])


def test_centreline_of_a_full_tube_is_the_backbone():
    rng = np.random.default_rng(2)
    backbone = _arc()
    pts = _ring_points(backbone, 2e-3, 20000, rng)
    line = binned_centreline(pts, backbone, n_bins=20)
    assert len(line.bin_index) == 20
    assert line.length == pytest.approx(np.linalg.norm(np.diff(backbone, axis=0), axis=1).sum())
    err = shape_error(pts, backbone)
    # a ring's centroid is on the axis, up to the arc's curvature over a bin and MC noise
    assert err.backbone_error < 2e-4
    assert err.tip_error < 3e-4
    assert err.arc_length_coverage == 1.0


def test_shifted_and_short_shapes_are_penalised():
    rng = np.random.default_rng(3)
    backbone = np.stack([np.zeros(21), np.zeros(21), np.linspace(0, 0.2, 21)], -1)
    pts = _ring_points(backbone, 1e-3, 20000, rng)
    shifted = shape_error(pts + np.array([5e-3, 0, 0]), backbone)
    assert shifted.backbone_error == pytest.approx(5e-3, abs=2e-4)
    assert shifted.tip_error == pytest.approx(5e-3, abs=3e-4)
    short = shape_error(pts[pts[:, 2] < 0.1], backbone)
    assert short.arc_length_coverage == pytest.approx(0.5)
    assert short.backbone_error < 2e-4
    # from the centroid of the last populated bin (z = 0.095 m) to the true tip (z = 0.2 m)
    assert short.tip_error == pytest.approx(0.105, abs=1e-3)


def test_shape_accuracy_of_a_tube_around_the_true_backbone():
    rng = np.random.default_rng(4)
    backbones = np.stack([_arc(radius=r) for r in (0.12, 0.3)])
    gmm = tube_mixture(backbones, 1.5e-3)
    clouds = [_ring_points(b, 1.5e-3, n, rng) for b, n in zip(backbones, (3000, 2500), strict=True)]
    trials = np.stack([backbones, backbones + np.array([0, 2e-3, 0])], axis=1)  # [B, M=2, S, 3]
    acc = shape_accuracy(gmm, clouds, trials, n_samples=3000, seed=5)
    assert acc.tip_error.shape == acc.chamfer.shape == (2,)
    # the truth is the trial mean, 1 mm off the tube's axis
    np.testing.assert_allclose(acc.backbone_error, 1e-3, atol=3e-4)
    np.testing.assert_allclose(acc.cloud_backbone_error, 1e-3, atol=3e-4)
    assert (acc.chamfer < 1.5e-3).all() and (acc.energy < 1e-3).all()
    far = shape_accuracy(tube_mixture(backbones + np.array([0.02, 0, 0]), 1.5e-3), clouds, trials)
    assert (far.chamfer > 10 * acc.chamfer).all() and (far.energy > 10 * acc.energy).all()
    metrics = acc.to_metrics()
    assert metrics["shape/tip_error"] == pytest.approx(acc.tip_error.mean())


def test_shape_bad_input(random_mixture):
    gmm = random_mixture(2, 2, seed=0)
    clouds = [np.zeros((50, 3))] * 2
    with pytest.raises(ValueError, match="backbones"):
        shape_accuracy(gmm, clouds, np.zeros((3, 10, 3)))
    with pytest.raises(ValueError, match="backbones"):
        shape_accuracy(gmm, clouds, np.zeros((2, 10)))
    with pytest.raises(ValueError, match="batch_size 2"):
        shape_accuracy(gmm, clouds[:1], np.zeros((2, 10, 3)))
    with pytest.raises(ValueError, match=r"a: expected shape \[n, 3\]"):
        chamfer_distance(np.zeros((4, 2)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="zero length"):
        shape_error(np.zeros((50, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="min_count"):
        shape_error(np.zeros((5, 3)), _arc())
