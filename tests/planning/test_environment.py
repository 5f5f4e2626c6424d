"""Environments: the procedural cavity, user meshes, validation and repair, real meshes."""

import logging

import numpy as np
import pytest
import trimesh
from omegaconf import OmegaConf

from tdcr_mdn.planning import Environment, base_pose_matrix, make_cavity
from tdcr_mdn.robot import TendonRobot
from tests.helpers.paths import ROBOT_YAML

HOME = np.column_stack([np.zeros(201), np.zeros(201), np.linspace(0.0, 0.2, 201)])


def test_cavity_is_watertight_seeded_and_fits_the_robot(cavity_env):
    env = cavity_env
    assert env.mesh.is_watertight and env.free_space == "cavity"
    assert 4000 <= env.n_triangles <= 8000
    assert env.path_is_free(HOME, clearance=0.01)
    again = make_cavity(seed=0)
    np.testing.assert_array_equal(again.vertices, env.vertices)
    other = make_cavity(seed=1)
    assert not np.array_equal(other.info["obstacle_centres"], env.info["obstacle_centres"])
    centres = env.info["obstacle_centres"]
    assert not env.is_free(centres).any()  # inside the obstacles
    assert not env.is_free([[0.0, 0.0, 0.5], [0.0, 0.0, -0.1]]).any()  # outside the wall
    # A straight segment through an obstacle crosses; pairs of points on either side of
    # an obstacle are free, the motion between them is not.
    c, r = centres[0], env.info["obstacle_radii"][0]
    side = np.cross(c, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    a, b = c + 1.5 * r * side, c - 1.5 * r * side
    assert env.is_free(np.stack([a, b])).all()
    assert env.segments_cross(a[None], b[None])[0]
    assert not env.segments_cross(HOME[:-1], HOME[1:]).any()
    # Under the cavity rule the free side of the surface is its inside.
    probe = np.vstack([centres, HOME[::50]])
    np.testing.assert_array_equal(env.inside(probe), env.contains(probe))
    np.testing.assert_array_equal(env.inside(probe), [False] * len(centres) + [True] * 5)


def test_queries_shapes_and_clearance(cavity_env):
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.1]])
    d = cavity_env.clearance(pts)
    assert d.shape == (2,)
    np.testing.assert_allclose(d[0], 0.025, atol=1e-4)  # the port radius
    q = cavity_env.closest_points(pts)
    np.testing.assert_allclose(np.linalg.norm(q - pts, axis=1), d, atol=1e-6)
    assert cavity_env.is_free(pts, clearance=0.024)[0]
    assert not cavity_env.is_free(pts, clearance=0.026)[0]
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        cavity_env.is_free(np.zeros(3))


def test_cavity_config_overrides(env_from_config):
    env = env_from_config("cavity", seed=3, n_obstacles=2)
    assert len(env.info["obstacle_radii"]) == 2


def _box(extent: float = 0.5) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=[extent] * 3)


def test_base_pose_and_scale_about_insertion_point():
    mesh = _box(0.4)
    env = Environment.from_mesh(
        mesh,
        base_pose={"position": [0.1, 0.0, 0.0], "direction": [1.0, 0.0, 0.0]},
        scale=0.5,
    )
    # The wall at mesh x = 0.2 is 0.1 m ahead of the base, 0.05 m after scaling by 0.5.
    hit = np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 0.06]])
    assert env.segments_cross(*hit)[0]
    assert not env.segments_cross(hit[0], np.array([[0.0, 0.0, 0.04]]))[0]
    assert env.free_space == "cavity"
    np.testing.assert_allclose(env.to_mesh_frame([[0.0, 0.0, 0.05]]), [[0.2, 0.0, 0.0]])
    pose = base_pose_matrix({"position": [0, 0, 0], "direction": [0, 1, 1], "roll": 0.3})
    np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(pose[:3, 2], np.array([0, 1, 1]) / np.sqrt(2))


def test_bad_meshes_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="no triangles"):
        Environment.from_mesh(trimesh.Trimesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3))))
    nan_mesh = _box()
    vertices = np.array(nan_mesh.vertices)
    vertices[2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        Environment.from_mesh(trimesh.Trimesh(vertices, nan_mesh.faces, process=False))
    with pytest.raises(ValueError, match=r"env\.scale=0\.001"):
        Environment.from_mesh(_box(200.0))  # a chest cavity in millimetres
    with pytest.raises(ValueError, match=r"env\.scale"):
        Environment.from_mesh(_box(1e-4))
    with pytest.raises(ValueError, match="outside the cavity"):
        Environment.from_mesh(_box(), base_pose={"position": [1.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="on the surface"):
        Environment.from_mesh(_box(0.5), base_pose={"position": [0.25, 0.0, 0.0]})
    open_box = _box()
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    with pytest.raises(ValueError, match="watertight"):
        Environment.from_mesh(open_box, free_space="cavity")
    soup = Environment.from_mesh(open_box)
    assert soup.free_space == "soup" and not soup.is_closed
    assert soup.inside([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]).all()  # no side is decided
    with pytest.raises(ValueError, match="free_space"):
        Environment.from_mesh(_box(), free_space="inside")
    with pytest.raises(FileNotFoundError, match=r"missing\.stl"):
        Environment.from_mesh(tmp_path / "missing.stl")
    garbage = tmp_path / "garbage.stl"
    garbage.write_text("not a mesh")
    with pytest.raises(ValueError, match=r"garbage\.stl"):
        Environment.from_mesh(garbage)
    with pytest.raises(ValueError, match="direction"):
        base_pose_matrix({"position": [0, 0, 0], "direction": [0, 0, 0]})
    with pytest.raises(ValueError, match="rotation"):
        base_pose_matrix(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_degenerate_and_duplicate_triangles_are_repaired_and_logged(tmp_path, caplog):
    box = _box()
    faces = np.vstack([box.faces, box.faces[:3], [[0, 0, 1]], [[0, 1, 1]]])
    path = tmp_path / "dirty.ply"
    trimesh.Trimesh(box.vertices, faces, process=False).export(path)
    with caplog.at_level(logging.WARNING, logger="tdcr_mdn.planning.environment"):
        env = Environment.from_mesh(path)
    assert env.n_triangles == len(box.faces)
    assert env.mesh.is_watertight and env.free_space == "cavity"
    assert "degenerate" in caplog.text and "duplicate" in caplog.text


@pytest.mark.parametrize(
    ("config", "file_name"),
    [
        ("collapse", "collapse-segmentation-reoriented-with-hole-3k.stl"),
        ("effusion", "effusion-region-6k-with-hole.stl"),
    ],
)
def test_real_meshes_load_and_home_shape_is_free(
    config, file_name, env_from_config, require_shared_mesh
):
    require_shared_mesh(file_name)
    env = env_from_config(config)
    assert env.free_space == "soup"
    # The straight zero-displacement shape lies in free space with more clearance than
    # the disks' radius (10 mm) and crosses no surface; 2 cm of room beyond the tip.
    assert env.path_is_free(HOME, clearance=0.011)
    ahead = env.segments_cross(np.zeros((1, 3)), np.array([[0.0, 0.0, 0.22]]))
    assert not ahead[0]


@pytest.mark.parametrize(
    ("config", "file_name"),
    [
        ("cavity", None),
        ("obstacle", None),
        ("collapse", "collapse-segmentation-reoriented-with-hole-3k.stl"),
        ("effusion", "effusion-region-6k-with-hole.stl"),
    ],
)
def test_robot_home_shape_and_body_are_free(
    config, file_name, env_from_config, require_shared_mesh
):
    """The simulated robot at zero displacements lies in free space, body included."""
    if file_name is not None:
        require_shared_mesh(file_name)
    env = env_from_config(config)
    robot_cfg = OmegaConf.load(ROBOT_YAML)
    robot = TendonRobot.from_config(robot_cfg)
    sol = robot.solve_displacements(np.zeros((1, robot.n_tendons)))
    backbone = sol.positions[0].numpy()
    # Every body point (tube and disks) is within the disk radius of the backbone.
    assert env.path_is_free(backbone, clearance=robot.disk_radius)
