"""The body mesh: fixed topology, closed pieces, analytic volume, vectorised vertices."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

from tdcr_mdn.robot import TendonRobot
from tests.helpers.robot_configs import robot_cfg


def polygon_area(radius: float, n: int) -> float:
    return 0.5 * n * radius**2 * math.sin(2 * math.pi / n)


@pytest.mark.parametrize(("n_nodes", "circle", "rings"), [(10, 12, 1), (19, 16, 2), (37, 24, 3)])
def test_straight_body_is_closed_with_analytic_volume(n_nodes, circle, rings):
    cfg = robot_cfg(
        gravity=None,
        n_nodes=n_nodes,
        **{"mesh.circle_vertices": circle, "mesh.rings_per_segment": rings},
    )
    robot = TendonRobot.from_config(cfg)
    sol = robot.solve_tensions(torch.zeros(1, 4))
    mesh = robot.body_mesh(sol, 0)
    assert isinstance(mesh, trimesh.Trimesh)
    pieces = mesh.split(only_watertight=False)
    assert len(pieces) == 1 + robot.disks.count
    for piece in pieces:
        assert piece.is_watertight and piece.is_winding_consistent
        assert piece.volume > 0  # outward normals
    tube = polygon_area(robot.backbone_radius, circle) * robot.length
    disk = polygon_area(robot.disk_radius, circle) * robot.disk_thickness
    volumes = sorted(p.volume for p in pieces)
    assert volumes[-1] == pytest.approx(tube, rel=1e-9)
    assert np.allclose(volumes[:-1], disk, rtol=1e-9)
    # and close to the round solids
    analytic = math.pi * robot.backbone_radius**2 * robot.length
    analytic += robot.disks.count * math.pi * robot.disk_radius**2 * robot.disk_thickness
    assert sum(volumes) == pytest.approx(analytic, rel=0.05)


def test_bent_body_keeps_topology_and_follows_the_backbone(reference_robot):
    lo, hi = reference_robot.displacement_limits
    g = torch.Generator().manual_seed(1)
    d = lo + (hi - lo) * torch.rand(5, 4, generator=g, dtype=torch.float64)
    sol = reference_robot.solve_displacements(d)
    faces = reference_robot.body_faces()
    vertices = reference_robot.body_vertices(sol)
    assert faces.dtype == np.int64 and faces.min() == 0
    assert vertices.shape == (5, faces.max() + 1, 3)
    assert vertices.dtype == np.float64
    for i in range(5):
        mesh = reference_robot.body_mesh(sol, i)
        assert np.array_equal(mesh.faces, faces)
        assert np.array_equal(mesh.vertices, vertices[i])
        pieces = mesh.split(only_watertight=False)
        assert all(p.is_watertight and p.volume > 0 for p in pieces)
        # the rings at the nodes: one backbone radius around the node, across its z axis
        mesh_def = reference_robot.mesh
        rings = vertices[i, : mesh_def.n_rings * mesh_def.n_circle].reshape(
            mesh_def.n_rings, mesh_def.n_circle, 3
        )[:: mesh_def.sub]
        offset = rings - sol.positions[i].numpy()[:, None]
        radius = np.linalg.norm(offset, axis=-1)
        assert np.allclose(radius, reference_robot.backbone_radius, rtol=1e-12)
        axial = np.einsum("snj,sj->sn", offset, sol.rotations[i, :, :, 2].numpy())
        assert np.abs(axial).max() < 1e-15
    positions, rotations = reference_robot.disk_poses(sol)
    assert positions.shape == (5, 9, 3) and rotations.shape == (5, 9, 3, 3)
    assert torch.equal(positions[:, -1], sol.positions[:, -1])  # the last disk at the tip


def test_body_vertices_of_unconverged_shapes_are_nan():
    robot = TendonRobot.from_config(robot_cfg(gravity=None, **{"solver.max_iterations": 1}))
    sol = robot.solve_displacements(torch.tensor([[0.03, 0.0, 0.0, 0.02]]))
    assert not bool(sol.converged[0])
    assert np.isnan(robot.body_vertices(sol)).all()


def test_body_mesh_index_checked(weightless_robot):
    sol = weightless_robot.solve_tensions(torch.zeros(2, 4))
    with pytest.raises(IndexError, match=r"index=2: solution holds 2 shapes"):
        weightless_robot.body_mesh(sol, 2)
