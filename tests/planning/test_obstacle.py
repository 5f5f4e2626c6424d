"""The "outside" free-space rule (a closed obstacle in open space) and conf/env/obstacle.yaml."""

import numpy as np
import pytest
import torch
import trimesh
from omegaconf import OmegaConf
from scipy.special import ndtr

from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.planning import Environment, point_bound
from tdcr_mdn.planning.cavity import make_obstacle
from tdcr_mdn.planning.validation import body_collisions, body_edges
from tdcr_mdn.robot import TendonRobot
from tests.helpers.paths import ROBOT_YAML

CENTRE = np.array([0.06, -0.02, 0.1])
RADIUS = 0.04
HOME = np.column_stack([np.zeros(201), np.zeros(201), np.linspace(0.0, 0.2, 201)])


@pytest.fixture(scope="module")
def sphere():
    """An icosphere obstacle and the largest gap between it and the true sphere, m."""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=RADIUS)
    mesh.apply_translation(CENTRE)
    # Vertices lie on the sphere; a face's centroid is the point of it nearest the centre.
    sag = RADIUS - np.linalg.norm(mesh.triangles_center - CENTRE, axis=1).min()
    return Environment(mesh, free_space="outside", name="sphere"), sag


def _shell_points(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points in a box around the sphere and their distance from its centre."""
    points = CENTRE + rng.uniform(-2.5 * RADIUS, 2.5 * RADIUS, (n, 3))
    return points, np.linalg.norm(points - CENTRE, axis=1)


def test_outside_rule_matches_the_analytic_sphere_and_trimesh_containment(sphere):
    env, sag = sphere
    assert env.is_closed and env.free_space == "outside"
    points, r = _shell_points(np.random.default_rng(0), 4000)
    decided = (r < RADIUS - sag - 1e-5) | (r > RADIUS + 1e-5)  # off the tessellation band
    assert decided.mean() > 0.9
    free = env.is_free(points)
    np.testing.assert_array_equal(free[decided], r[decided] > RADIUS)
    np.testing.assert_array_equal(env.inside(points)[decided], r[decided] > RADIUS)
    np.testing.assert_array_equal(env.contains(points)[decided], r[decided] < RADIUS)
    np.testing.assert_array_equal(env.inside(points), ~env.mesh.contains(points))
    # Unsigned distance to the surface, on either side, within the tessellation's sag.
    d = env.clearance(points)
    np.testing.assert_allclose(d, np.abs(r - RADIUS), atol=sag + 1e-6)
    margin = 0.01
    with_margin = env.is_free(points, clearance=margin)
    clear = (r > RADIUS + margin + 1e-5) | (r < RADIUS + margin - sag - 1e-5)
    np.testing.assert_array_equal(with_margin[clear], r[clear] > RADIUS + margin)


def test_outside_rule_motions_collide_when_they_cross_the_obstacle(sphere):
    env, _ = sphere
    side = np.array([0.0, 0.0, 1.0])
    a = CENTRE - np.array([2 * RADIUS, 0.0, 0.0])
    through, past = CENTRE + np.array([2 * RADIUS, 0.0, 0.0]), a + 2 * RADIUS * side
    assert env.is_free(np.stack([a, through, past])).all()
    assert env.segments_cross(a[None], through[None])[0]  # straight through the obstacle
    assert not env.segments_cross(a[None], past[None])[0]
    assert not env.path_is_free(np.stack([a, through]))
    detour = np.stack([a, a + 1.5 * RADIUS * side, through + 1.5 * RADIUS * side, through])
    assert env.path_is_free(detour)
    assert env.segments_cross(CENTRE[None], a[None])[0]  # from inside out
    assert not env.path_is_free(CENTRE[None])  # a point inside is not free


def test_body_inside_the_obstacle_collides_without_crossing_its_surface(sphere):
    """A body wholly inside the obstacle crosses no triangle: only containment catches it."""
    env, _ = sphere
    box = trimesh.creation.box(extents=[0.01] * 3)
    edges = body_edges(box.faces)
    inside = (box.vertices + CENTRE)[None]
    outside = (box.vertices + CENTRE + [0.0, 0.0, 2 * RADIUS])[None]
    assert not env.segments_cross(inside[0, edges[:, 0]], inside[0, edges[:, 1]]).any()
    np.testing.assert_array_equal(
        body_collisions(env, np.concatenate([inside, outside]), edges), [True, False]
    )
    np.testing.assert_array_equal(
        body_collisions(env, np.concatenate([inside, outside]), edges, clearance=1e-3),
        [True, False],
    )


def test_point_bound_beside_a_convex_obstacle_is_one_half_space(sphere):
    """Outside a convex obstacle the tangent plane at the nearest point bounds it: the bound
    is Phi(-d / sigma) exactly; a mean inside the obstacle gives 1."""
    env, _ = sphere
    sigma = 0.005
    means = CENTRE + np.array([[RADIUS + 0.005, 0.0, 0.0], [0.0, RADIUS + 0.012, 0.0], [0.0] * 3])
    gmm = GaussianMixture(
        weights=torch.ones(3, 1, dtype=torch.float64),
        means=torch.from_numpy(means[:, None]),
        precision_factors=torch.eye(3, dtype=torch.float64).expand(3, 1, 3, 3) / sigma,
    )
    expected = ndtr(-env.clearance(means[:2]) / sigma)
    np.testing.assert_allclose(point_bound(gmm, env)[:2], expected, rtol=1e-5)
    assert point_bound(gmm, env)[2] == 1.0


def test_an_open_mesh_or_a_base_inside_is_refused_for_the_outside_rule():
    open_sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    open_sphere.update_faces(np.arange(len(open_sphere.faces)) != 0)
    away = {"position": [0.2, 0.0, 0.0]}
    with pytest.raises(ValueError, match=r"free_space='outside' needs a watertight mesh.*3 edges"):
        Environment.from_mesh(open_sphere, free_space="outside", base_pose=away)
    with pytest.raises(ValueError, match=r"closed obstacle"):
        Environment(open_sphere, free_space="outside")
    closed = Environment.from_mesh(
        open_sphere, free_space="outside", base_pose=away, cap_holes=True
    )
    assert closed.mesh.is_watertight and len(closed.info["holes"]["capped"]) == 1
    with pytest.raises(ValueError, match="inside the obstacle"):
        Environment.from_mesh(trimesh.creation.icosphere(radius=0.05), free_space="outside")
    with pytest.raises(ValueError, match=r"free_space='outside' if the mesh is an obstacle"):
        Environment.from_mesh(trimesh.creation.icosphere(radius=0.05), base_pose=away)
    with pytest.raises(ValueError, match=r"allowed are \('cavity', 'outside', 'soup'\)"):
        Environment(trimesh.creation.icosphere(radius=0.05), free_space="auto")


def test_obstacle_config_leaves_home_free_and_is_within_the_robots_reach(env_from_config):
    env = env_from_config("obstacle")
    assert env.free_space == "outside" and env.mesh.is_watertight
    assert env.path_is_free(HOME, clearance=0.03)  # 35 mm from the backbone, the disks 10 mm
    np.testing.assert_allclose(env.info["home_clearance"], 0.035, atol=1e-3)
    centre = env.info["centre"]
    np.testing.assert_allclose([np.hypot(*centre[:2]), centre[2]], [0.07, 0.10], atol=1e-12)
    robot = TendonRobot.from_config(OmegaConf.load(ROBOT_YAML))
    # Pull the tendon(s) on the obstacle's side: the body bends into it.
    angles = np.radians([0.0, 120.0, 240.0])
    towards = np.cos(angles - np.arctan2(centre[1], centre[0]))
    d = np.zeros((2, robot.n_tendons))
    d[1, :3] = 0.03 * np.clip(towards, 0.0, None)
    sol = robot.solve_displacements(d)
    assert sol.converged.all()
    hits = body_collisions(env, robot.body_vertices(sol), body_edges(robot.body_faces()))
    np.testing.assert_array_equal(hits, [False, True])


def test_obstacle_seed_shape_and_placement_errors():
    a, b = make_obstacle(seed=0), make_obstacle(seed=1)
    assert not np.allclose(a.info["centre"], b.info["centre"])
    np.testing.assert_array_equal(make_obstacle(seed=0).vertices, a.vertices)
    box = make_obstacle(shape="box", azimuth_deg=90.0, extents=(0.06, 0.04, 0.08), rounding=0.01)
    assert box.mesh.is_watertight and box.free_space == "outside"
    np.testing.assert_allclose(box.mesh.bounds[1] - box.mesh.bounds[0], [0.04, 0.06, 0.08], 1e-3)
    np.testing.assert_allclose(box.info["home_clearance"], 0.07 - 0.03, atol=1e-6)
    with pytest.raises(ValueError, match=r"env\.shape='cone'"):
        make_obstacle(shape="cone")
    with pytest.raises(ValueError, match=r"env\.axis_clearance=0\.02"):
        make_obstacle(axis_distance=0.05)  # 15 mm from the axis
    with pytest.raises(ValueError, match="rounding"):
        make_obstacle(shape="box", rounding=0.05)
