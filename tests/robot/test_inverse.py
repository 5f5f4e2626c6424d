"""Point-to-body distances and the fit of effective tendon displacements to point clouds.

The distances are checked against trimesh's exact (brute-force) distance to the robot's own
body mesh; the fit against clouds sampled with trimesh on that mesh at known displacements,
and end to end against the simulated lab, whose true effective displacements are known.
"""

from __future__ import annotations

import math

import numpy as np
import open3d as o3d
import pytest
import torch
import trimesh

from tdcr_mdn.robot import TendonRobot, inverse
from tdcr_mdn.robot.inverse import ActuationFit, body_distance, body_signed_distance, fit_actuation
from tests.helpers.lab import simulated_lab
from tests.helpers.robot_configs import robot_cfg

CIRCLE = 64  # mesh vertices per circle: the mesh's faceting stays far below the tolerances


@pytest.fixture(scope="module")
def robot() -> TendonRobot:
    return TendonRobot.from_config(robot_cfg(**{"mesh.circle_vertices": CIRCLE}))


@pytest.fixture(scope="module")
def shapes(robot):
    """Two strongly bent shapes, one with the helical tendon slack, one with all taut."""
    return robot.solve_displacements(
        torch.tensor([[0.03, 0.0, -0.005, -0.008], [0.0, 0.025, 0.01, 0.02]])
    )


def _faceting(robot: TendonRobot) -> float:
    """Largest gap between a circle of the body and the mesh's inscribed polygon, m."""
    return max(robot.disk_radius, robot.backbone_radius) * (1.0 - math.cos(math.pi / CIRCLE))


def _inside_any(pieces: list[trimesh.Trimesh], points: np.ndarray) -> np.ndarray:
    """``[N]`` bool: the point lies inside some closed piece (open3d's ray parity)."""
    inside = np.zeros(len(points), dtype=bool)
    query = o3d.core.Tensor(points.astype(np.float32))
    for piece in pieces:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(piece.vertices.astype(np.float32)),
            o3d.core.Tensor(piece.faces.astype(np.uint32)),
        )
        inside |= scene.compute_occupancy(query).numpy() > 0
    return inside


def test_body_distance_matches_trimesh_on_the_body_mesh(robot, shapes) -> None:
    rng = np.random.default_rng(0)
    for b in range(shapes.batch_size):
        mesh = robot.body_mesh(shapes, b)
        pieces = mesh.split(only_watertight=False)
        nodes = shapes.positions[b, rng.integers(0, robot.n_nodes, 300)].numpy()
        points = nodes + rng.normal(0.0, 0.006, nodes.shape)
        ours = body_signed_distance(robot, shapes[b], points[None])[0].numpy()
        np.testing.assert_array_equal(body_distance(robot, shapes[b], points[None])[0], abs(ours))
        inside = _inside_any(pieces, points)
        assert 0.05 < inside.mean() < 0.4
        # Outside the body: the distance to the mesh (every triangle tried). The polygons are
        # inscribed in the circles, so the mesh is at most the faceting farther away.
        _, exact, _ = trimesh.proximity.closest_point_naive(mesh, points[~inside])
        gap = exact - ours[~inside]
        assert gap.max() <= _faceting(robot) + 1e-7 and gap.min() >= -1e-7
        assert np.median(np.abs(gap)) < 0.2 * _faceting(robot)
        # Inside: minus the depth below the surface of the piece the point is deepest in.
        depth = np.zeros(inside.sum())
        for piece in pieces:
            within = _inside_any([piece], points[inside])
            if within.any():
                _, d, _ = trimesh.proximity.closest_point_naive(piece, points[inside][within])
                depth[within] = np.maximum(depth[within], d)
        np.testing.assert_allclose(-ours[inside], depth, atol=_faceting(robot) + 1e-7)


def test_one_piece_distance_is_the_union_distance_at_the_nearest_piece(robot, shapes) -> None:
    """The fit's Jacobian differentiates each point's distance to its nearest piece."""
    rng = np.random.default_rng(1)
    points = shapes.positions[:, rng.integers(0, robot.n_nodes, 400)]
    points = points + torch.from_numpy(rng.normal(0.0, 0.008, points.shape))
    body = inverse.body_pieces(robot, shapes)
    union, nearest = inverse._blocked_sdf(points, body)
    torch.testing.assert_close(inverse._sdf_of(points, body, nearest), union, rtol=0, atol=1e-12)


def test_bad_points_name_the_argument(robot, shapes) -> None:
    with pytest.raises(ValueError, match=r"points: expected \[B=2, N, 3\]"):
        body_distance(robot, shapes, np.zeros((1, 5, 3)))
    with pytest.raises(ValueError, match="clouds\\[1\\]: expected a non-empty"):
        fit_actuation(robot, [np.zeros((5, 3)), np.zeros((0, 3))], np.zeros((2, 4)))
    with pytest.raises(ValueError, match="loss='l1': allowed"):
        fit_actuation(robot, [np.zeros((5, 3))], np.zeros((1, 4)), loss="l1")
    with pytest.raises(ValueError, match=r"commanded: expected \[B, T=4\]"):
        fit_actuation(robot, [np.zeros((5, 3))], np.zeros((1, 3)))


def _surface_samples(robot: TendonRobot, solution, n: int, seed: int) -> list[np.ndarray]:
    """``n`` points per shape, uniform on the body's outer surface: trimesh samples the
    mesh, and samples inside another piece (where the tube runs through a disk) are dropped."""
    clouds = []
    for b in range(solution.batch_size):
        mesh = robot.body_mesh(solution, b)
        points, faces = trimesh.sample.sample_surface(mesh, 2 * n, seed=seed + b)
        label = trimesh.graph.connected_component_labels(mesh.face_adjacency, len(mesh.faces))
        inner = np.zeros(len(points), dtype=bool)
        for piece in np.unique(label):
            other = label[faces] != piece
            inner[other] |= _inside_any([mesh.submesh([label == piece])[0]], points[other])
        clouds.append(points[~inner][:n])
    return clouds


@pytest.fixture(scope="module")
def synthetic(robot):
    """Eight captures at known displacements: clean surface samples of the body mesh."""
    rng = np.random.default_rng(2)
    true = rng.uniform(-0.005, 0.035, (8, 4))
    solution = robot.solve_displacements(true, check_limits=False)
    assert bool(solution.converged.all())
    return true, solution, _surface_samples(robot, solution, 860, seed=3)


def _error_along_seen_directions(fit: ActuationFit, true: np.ndarray, taut: np.ndarray):
    """Fit errors projected on the eigenvectors of each capture's covariance (taut tendons):
    the predicted standard deviations and the errors, both flattened."""
    std, err = [], []
    for b in range(len(true)):
        t = taut[b]
        cov = fit.covariance[b][np.ix_(t, t)]
        values, vectors = np.linalg.eigh(cov)
        std.append(np.sqrt(values))
        err.append(vectors.T @ (fit.effective[b][t] - true[b, t]))
    return np.concatenate(std), np.concatenate(err)


def test_fit_recovers_known_displacements_from_noisy_clouds_with_outliers(robot, synthetic):
    true, solution, surface = synthetic
    taut = solution.tensions.numpy() > 0
    rng = np.random.default_rng(4)
    start = true + rng.choice([-5e-4, 5e-4], true.shape)
    clean = fit_actuation(robot, surface, start)
    assert clean.converged.all() and np.array_equal(clean.taut, taut)
    # Noise-free: only the mesh's faceting (points up to 12 um inside the round body) is left.
    assert np.abs(clean.effective - true)[taut].max() < 3e-5
    assert float(clean.residual_rms.max()) < 3e-5

    noisy = []
    for cloud in surface:
        cloud = cloud + rng.normal(0.0, 1e-3, cloud.shape)
        out = rng.random(len(cloud)) < 0.05  # outliers 5 mm to 30 mm off the body
        push = rng.normal(size=(int(out.sum()), 3))
        push *= rng.uniform(0.005, 0.03, (len(push), 1)) / np.linalg.norm(push, axis=1)[:, None]
        cloud[out] += push
        noisy.append(cloud)
    fit = fit_actuation(robot, noisy, start)
    assert fit.converged.all() and np.array_equal(fit.taut, taut)
    assert (fit.n_points == 512).all()
    np.testing.assert_allclose(fit.residual_rms, 1e-3, rtol=0.15)
    assert ((fit.inlier_fraction > 0.93) & (fit.inlier_fraction < 0.99)).all()
    # Slack tendons are not seen: they are reported at the commanded (start) value.
    np.testing.assert_array_equal(fit.effective[~taut], start[~taut])
    # The directions the cloud sees well (predicted std < 50 um: all but the tendons' common
    # mode, which compresses the backbone and which only the disks' faces see) are found to
    # a few hundredths of a millimetre (measured: 0.06 mm at most); the common mode only to
    # its predicted spread (0.1-0.3 mm here), which the covariance reports within a factor 2.
    std, err = _error_along_seen_directions(fit, true, taut)
    seen = std < 5e-5
    assert seen.mean() > 0.5 and np.abs(err[seen]).max() < 1e-4
    assert np.sqrt(np.mean((err / std) ** 2)) < 3.0
    # The fitted body: the tip, which the common mode moves most, 0.33 mm RMS from the
    # true one (below the noise of each point).
    tip = (fit.solution.positions[:, -1] - solution.positions[:, -1]).norm(dim=-1)
    assert float(tip.square().mean().sqrt()) < 5e-4


def test_fit_stops_at_once_when_no_tendon_is_taut(robot) -> None:
    """All tendons slack: the shape does not depend on the displacements, nothing to fit."""
    commanded = np.full((1, 4), -0.008)
    sol = robot.solve_displacements(commanded)
    assert not bool((sol.tensions > 0).any())
    cloud = _surface_samples(robot, sol, 300, seed=5)
    fit = fit_actuation(robot, cloud, commanded)
    assert fit.converged.all() and fit.iterations[0] == 1
    np.testing.assert_array_equal(fit.effective, commanded)
    assert not fit.taut.any() and not fit.covariance.any()


# ------------------------------------------------------------------ the simulated lab
@pytest.fixture(scope="module")
def lab_captures(tmp_path_factory):
    """A tiny simulated data set and the simulator's true effective displacement of each of
    its captures (read from the protocol's trial shards: tests only, never by the fit)."""
    robot, result, truth = simulated_lab(
        tmp_path_factory.mktemp("lab"), name="fit", grid_points=4, n_configs=8, n_test=1,
        n_starts=4, shard_size=8,
    )  # fmt: skip
    clouds, commanded, true = [], [], []
    for split in (result.train, result.test):
        for i, grid_index in enumerate(split.meta["grid_indices"]):
            points, trials = split.cloud(i), split.cloud_trials(i)
            for j in range(split.n_trials):
                clouds.append(points[trials == j])
                commanded.append(split.configs[i])
                true.append(truth[grid_index][j])
    return robot, clouds, np.asarray(commanded, dtype=np.float64), np.asarray(true)


def _differential(x: np.ndarray, taut: np.ndarray) -> np.ndarray:
    """Each capture's displacements among its taut tendons minus their mean (the common
    mode, which compresses the backbone, removed), flattened."""
    return np.concatenate([x[b, t] - x[b, t].mean() for b, t in enumerate(taut) if t.sum() > 1])


def test_fit_finds_the_simulators_effective_displacements(lab_captures) -> None:
    robot, clouds, commanded, true = lab_captures
    fit = fit_actuation(robot, clouds, commanded)
    assert fit.converged.mean() >= 0.9
    truth = robot.solve_displacements(true, check_limits=False)
    nominal = robot.solve_displacements(commanded, check_limits=False)
    taut = truth.tensions.numpy() > 0
    assert (fit.taut == taut).mean() > 0.95
    # The tendons' differential displacements (what bends the robot) to below half the
    # hysteresis spread about the commanded ones (measured: 0.06 mm vs 0.18 mm RMS).
    err = _differential(fit.effective - true, taut)
    spread = _differential(true - commanded, taut)
    assert np.sqrt(np.mean(err**2)) < 0.5 * np.sqrt(np.mean(spread**2))
    # The fitted shape: tip 0.26 mm RMS from the true one, which is 1.7 mm from the nominal.
    tip_fit = (fit.solution.positions[:, -1] - truth.positions[:, -1]).norm(dim=-1)
    tip_nominal = (nominal.positions[:, -1] - truth.positions[:, -1]).norm(dim=-1)
    assert float(tip_fit.square().mean().sqrt()) < 0.25 * float(tip_nominal.square().mean().sqrt())
    assert np.median(fit.residual_rms) < 1.2e-3  # the sensor's noise, about 0.8 mm
