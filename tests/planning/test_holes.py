"""Open boundary loops and their caps: synthetic meshes with known holes, the real meshes."""

import logging

import numpy as np
import trimesh

from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.holes import boundary_loops, cap_holes, cone_cap

EFFUSION = "effusion-region-6k-with-hole.stl"
COLLAPSE = "collapse-segmentation-reoriented-with-hole-3k.stl"


def _box_without(sides: list[int], extent: float = 0.2) -> trimesh.Trimesh:
    """A box (centred at the origin) missing the faces whose normal is +-x, +-y, +-z.

    ``sides`` index the directions +x, -x, +y, -y, +z, -z (0..5).
    """
    box = trimesh.creation.box(extents=[extent] * 3)
    directions = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    drop = np.zeros(len(box.faces), dtype=bool)
    for side in sides:
        drop |= box.face_normals @ directions[side] > 0.99
    box.update_faces(~drop)
    return box


def _through(points: np.ndarray, normal: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    return points - h * normal, points + h * normal


def test_a_missing_box_face_is_one_loop_and_its_cap_closes_the_box():
    box = _box_without([4])  # no +z face
    (loop,) = boundary_loops(box)
    assert loop.n_edges == loop.n_rim == 4 and not loop.flap
    np.testing.assert_allclose(loop.centre, [0.0, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(loop.radius, 0.1 * np.sqrt(2), rtol=1e-12)
    capped, report = cap_holes(box)
    assert capped.is_watertight and capped.is_winding_consistent
    assert boundary_loops(capped) == []
    assert len(report["capped"]) == 1 and report["insertion_hole"] is None
    np.testing.assert_allclose(capped.volume, 0.2**3, rtol=1e-12)  # the cap is the lost face
    # A motion out through the missing face crossed nothing; now it crosses the cap.
    starts, ends = _through(np.array([[0.03, -0.04, 0.1]]), np.array([0.0, 0.0, 1.0]), 0.05)
    assert not Environment(box, free_space="soup").segments_cross(starts, ends)[0]
    assert Environment(capped, free_space="soup").segments_cross(starts, ends)[0]


def test_the_insertion_hole_stays_open_and_the_others_are_capped(caplog):
    box = _box_without([4, 5])  # open on +z (the robot enters there) and on -z
    with caplog.at_level(logging.INFO, logger="tdcr_mdn.planning.environment"):
        env = Environment.from_mesh(
            box, base_pose={"position": [0.0, 0.0, 0.1]}, cap_holes=True, name="two-holes"
        )
    (left,) = boundary_loops(env.mesh)
    np.testing.assert_allclose(left.centre, [0.0, 0.0, 0.0], atol=1e-12)  # at the base
    holes = env.info["holes"]
    assert holes["insertion_hole"]["edges"] == 4 and holes["insertion_hole"]["distance"] < 1e-12
    (cap,) = holes["capped"]
    np.testing.assert_allclose(cap["centre"], [0.0, 0.0, -0.2], atol=1e-12)  # base frame
    np.testing.assert_allclose(cap["diameter"], 0.2 * np.sqrt(2), rtol=1e-12)
    assert holes["failed"] == [] and env.free_space == "soup"
    assert "two-holes: capped 1 open boundary loops" in caplog.text
    assert "kept the insertion hole (4 edges" in caplog.text
    # Without capping, the same mesh keeps both holes.
    uncapped = Environment.from_mesh(box, base_pose={"position": [0.0, 0.0, 0.1]})
    assert len(boundary_loops(uncapped.mesh)) == 2 and "holes" not in uncapped.info


def test_a_loop_through_a_junction_edge_is_closed_and_a_flap_rim_is_recognised():
    """A triangle hanging off a box edge: the edge has 3 triangles, the flap's 2 others 1.

    Edges with one triangle form an open chain (2 edges); the odd edges a closed loop of 3.
    """
    box = trimesh.creation.box(extents=[0.2] * 3)
    a, b = box.edges_unique[0]
    tip = len(box.vertices)
    vertices = np.vstack([box.vertices, (box.vertices[a] + box.vertices[b]) / 2 + 0.05])
    mesh = trimesh.Trimesh(vertices, np.vstack([box.faces, [[a, b, tip]]]), process=False)
    (loop,) = boundary_loops(mesh)
    assert (loop.n_edges, loop.n_rim, loop.flap) == (3, 2, True)
    capped, report = cap_holes(mesh)
    assert boundary_loops(capped) == [] and report["flaps"] == 1


def test_a_collinear_loop_cannot_be_capped_and_is_reported():
    vertices = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]])
    slit = trimesh.Trimesh(vertices, [[0, 1, 2]], process=False)  # a triangle of zero area
    (loop,) = boundary_loops(slit)
    assert len(cone_cap(slit.vertices, loop)[1]) == 0
    capped, report = cap_holes(slit)
    assert report["capped"] == [] and len(report["failed"]) == 1
    assert len(capped.faces) == 1


def test_effusion_holes_are_capped_except_the_insertion_hole(env_from_config, require_shared_mesh):
    require_shared_mesh(EFFUSION)
    open_env = env_from_config("effusion", cap_holes=False)
    env = env_from_config("effusion")
    before = boundary_loops(open_env.mesh)
    holes = env.info["holes"]
    # 27 loops of odd edges: the insertion hole and 26 others (19 of them flap rims).
    assert len(before) == 27 and len(holes["capped"]) == 26 and holes["flaps"] == 19
    assert holes["failed"] == [] and holes["insertion_hole"]["edges"] == 26
    (left,) = boundary_loops(env.mesh)
    assert left.n_edges == 26 and np.linalg.norm(left.centre) < 1e-3  # at the base
    # The count: 28 chains of one-triangle edges besides the insertion hole (some
    # close through junction edges, two pairs of chains into one loop each).
    rim = open_env.mesh.edges_sorted[trimesh.grouping.group_rows(open_env.mesh.edges_sorted, 1)]
    assert len(trimesh.graph.connected_components(rim, min_len=1)) == 29
    # Points on every cap, a short segment across it each: before capping some crossed
    # nothing (a leak: at least the hole 0.13 m from the base, in the robot's reach);
    # after capping every one crosses.
    rng = np.random.default_rng(0)
    leaked = []
    for loop in before:
        if loop.n_edges == 26:
            continue
        starts, ends = _cap_segments(open_env.vertices, loop, rng)
        assert env.segments_cross(starts, ends).all()
        leaked.append(float(1.0 - open_env.segments_cross(starts, ends).mean()))
    assert sum(f > 0 for f in leaked) >= 5 and max(leaked) > 0.5


def _cap_segments(vertices: np.ndarray, loop, rng: np.random.Generator, n: int = 10):
    """Segments across a loop's cone cap at ``n`` random points of each cap triangle."""
    apex, triangles = cone_cap(vertices, loop)
    a, b = vertices[triangles[:, 0]], vertices[triangles[:, 1]]
    normal = np.cross(b - a, apex - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    w = rng.dirichlet([1.0, 1.0, 1.0], size=(len(a), n))
    points = w[..., :1] * a[:, None] + w[..., 1:2] * b[:, None] + w[..., 2:] * apex
    h = 0.25 * loop.radius
    return (points - h * normal[:, None]).reshape(-1, 3), (points + h * normal[:, None]).reshape(
        -1, 3
    )


def test_collapse_has_no_hole_but_the_insertion_hole(env_from_config, require_shared_mesh):
    require_shared_mesh(COLLAPSE)
    env = env_from_config("collapse")
    holes = env.info["holes"]
    assert holes["capped"] == [] and holes["failed"] == []
    assert holes["insertion_hole"]["edges"] == 23
    (left,) = boundary_loops(env.mesh)
    assert left.n_edges == 23 and np.linalg.norm(left.centre) < 1e-3
