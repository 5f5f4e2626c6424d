"""Open boundary loops of a triangle mesh, and caps that close them.

Under the ``"soup"`` rule a motion collides when it crosses a triangle, so a hole in a
surface lets free space leak through it. Segmented organ meshes have such holes: gaps
between pieces and missing triangles, besides the insertion hole the robot enters by.

*Loops.* An edge used by an odd number of triangles is where the surface ends: a rim
edge (one triangle) or a junction where a loose piece ends on another surface (three).
These edges are the boundary of the surface in the mod-2 sense; every vertex touches an
even number of them, so each connected set of them is a closed loop (or loops touching
at a vertex). With only one-triangle edges some rims would be open chains that close
through junction edges, so counting those chains gives more, and open, "loops".

*Caps.* Each loop is capped by a cone: one new vertex at the mean of the loop's
vertices and one triangle from every loop edge to it, wound against the triangles the
edge already has. Every loop edge then has an even number of triangles, and so does
every new edge (a loop vertex has an even number of loop edges), so no loop is left;
and a cone spans its loop, so any path through the loop crosses it, star-shaped rim
or not. A cone lies inside the convex hull of its loop. (trimesh's ``fill_holes``
follows only one-triangle edges, so it cannot close loops through junctions.) A loop
whose cone would have no area (collinear vertices) cannot be capped; nothing passes
through it either.

Some loops are the rims of *flaps*: a small piece that hangs off the surface by one
edge (a triangle or two, common in segmented meshes). Its own triangles span its rim,
so nothing leaks there; the cap closes it into a thin pocket, and the report counts
such loops apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

_MIN_CAP_AREA = 1e-14  # m^2; a cap triangle below it is degenerate and dropped


@dataclass(frozen=True)
class BoundaryLoop:
    """One closed set of odd edges (see the module docstring).

    Attributes:
        edges: ``[E, 2]`` vertex indices, each edge in the direction a cap triangle must
            traverse it (against the triangles it has).
        n_rim: how many of the edges have a single triangle (the rest are junctions).
        centre: ``[3]`` mean of the loop's vertices, mesh units.
        radius: largest distance of a loop vertex from ``centre``, mesh units.
        flap: the loop is the whole rim of a small piece that hangs off the rest of the
            mesh (at most half the triangles, a vertex shared with another piece), which
            spans it already.
    """

    edges: np.ndarray
    n_rim: int
    centre: np.ndarray
    radius: float
    flap: bool

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    def summary(self, origin: np.ndarray | None = None) -> dict[str, Any]:
        """Plain facts for reports: edges, size, centre and distance from ``origin``."""
        origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
        return {
            "edges": self.n_edges,
            "rim_edges": self.n_rim,
            "diameter": 2.0 * self.radius,
            "centre": [float(x) for x in self.centre],
            "distance": float(np.linalg.norm(self.centre - origin)),
            "flap": self.flap,
        }


def boundary_loops(mesh: trimesh.Trimesh) -> list[BoundaryLoop]:
    """The mesh's open boundary loops (edges with an odd triangle count), largest first."""
    faces = np.asarray(mesh.faces, dtype=np.int64)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    edges, inverse, counts = np.unique(
        np.sort(directed, axis=1), axis=0, return_inverse=True, return_counts=True
    )
    # Net traversal low -> high index over an edge's triangles; a cap goes the other way.
    net = np.zeros(len(edges), dtype=np.int64)
    np.add.at(net, inverse.ravel(), np.where(directed[:, 0] < directed[:, 1], 1, -1))
    odd = counts % 2 == 1
    if not odd.any():
        return []
    odd_edges = edges[odd]
    cap_edges = np.where((net[odd] > 0)[:, None], odd_edges[:, ::-1], odd_edges)
    piece_rims = _piece_rims(mesh, faces, set(np.unique(odd_edges).tolist()))
    label = _component_labels(odd_edges)
    loops = []
    for k in np.unique(label):
        mine = label == k
        loop_vertices = np.unique(odd_edges[mine])
        centre = vertices[loop_vertices].mean(axis=0)
        loops.append(
            BoundaryLoop(
                edges=cap_edges[mine],
                n_rim=int((counts[odd][mine] == 1).sum()),
                centre=centre,
                radius=float(np.linalg.norm(vertices[loop_vertices] - centre, axis=1).max()),
                flap=frozenset(map(tuple, odd_edges[mine].tolist())) in piece_rims,
            )
        )
    return sorted(loops, key=lambda loop: (-loop.n_edges, -loop.radius))


def _component_labels(edges: np.ndarray) -> np.ndarray:
    """Connected-component label of every edge ``[E, 2]`` of a graph -> ``[E]``."""
    groups = trimesh.graph.connected_components(edges, min_len=1)
    vertex_label = {int(v): k for k, group in enumerate(groups) for v in group}
    return np.array([vertex_label[int(a)] for a in edges[:, 0]], dtype=np.int64)


def _piece_rims(
    mesh: trimesh.Trimesh, faces: np.ndarray, loop_vertices: set[int]
) -> set[frozenset[tuple[int, int]]]:
    """The odd edges of each flap-like piece at a loop.

    Pieces are triangles joined across two-triangle edges; a flap-like piece has at most
    half the mesh's triangles and shares a vertex with another piece (it hangs off it).
    """
    pieces = trimesh.graph.connected_components(
        mesh.face_adjacency, nodes=np.arange(len(faces)), min_len=1
    )
    label = np.empty(len(faces), dtype=np.int64)
    for k, piece in enumerate(pieces):
        label[piece] = k
    # pieces per vertex: a vertex of two pieces joins them
    pairs = np.unique(np.column_stack([faces.ravel(), np.repeat(label, 3)]), axis=0)
    shared = set(np.flatnonzero(np.bincount(pairs[:, 0]) > 1).tolist())
    rims = set()
    for piece in pieces:
        piece_vertices = set(faces[piece].ravel().tolist())
        if 2 * len(piece) > len(faces) or not (
            piece_vertices & loop_vertices and piece_vertices & shared
        ):
            continue
        edges, counts = np.unique(
            np.sort(faces[piece][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1),
            axis=0,
            return_counts=True,
        )
        rims.add(frozenset(map(tuple, edges[counts % 2 == 1].tolist())))
    return rims


def cone_cap(vertices: np.ndarray, loop: BoundaryLoop) -> tuple[np.ndarray, np.ndarray]:
    """The cone over a loop: apex ``[3]`` and triangles ``[E, 3]`` (``-1`` = the apex).

    Triangles with no area are dropped (none are left for a collinear loop).
    """
    a, b = vertices[loop.edges[:, 0]], vertices[loop.edges[:, 1]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, loop.centre - a), axis=1)
    keep = area > _MIN_CAP_AREA
    triangles = np.column_stack([loop.edges, np.full(len(loop.edges), -1)])
    return loop.centre, triangles[keep]


def cap_holes(
    mesh: trimesh.Trimesh, *, insertion_point: Any = None
) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """Cap every open boundary loop but the insertion hole (cones, see the module docstring).

    Args:
        mesh: the mesh (any units; the report's lengths are in the same units).
        insertion_point: ``[3]`` where the robot enters (the base position). The
            insertion hole is the loop nearest to it whose centre lies within half the
            loop's radius of it; it stays open. ``None``: every loop is capped.

    Returns:
        ``(capped mesh, report)``. The report has ``capped`` and ``failed`` (lists of
        :meth:`BoundaryLoop.summary` dicts, distances from ``insertion_point``),
        ``insertion_hole`` (one summary or None), ``flaps`` (capped loops that were flap
        rims) and ``method``.
    """
    origin = np.zeros(3) if insertion_point is None else np.asarray(insertion_point, float)
    loops = boundary_loops(mesh)
    keep = _insertion_hole(loops, None if insertion_point is None else origin)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    new_vertices, new_faces = [vertices], [np.asarray(mesh.faces, dtype=np.int64)]
    capped, failed = [], []
    n_vertices = len(vertices)
    for i, loop in enumerate(loops):
        if i == keep:
            continue
        apex, triangles = cone_cap(vertices, loop)
        if len(triangles) == 0:
            failed.append(loop.summary(origin))
            continue
        triangles = np.where(triangles < 0, n_vertices, triangles)
        new_vertices.append(apex[None])
        new_faces.append(triangles)
        n_vertices += 1
        capped.append(loop.summary(origin))
    out = trimesh.Trimesh(np.vstack(new_vertices), np.vstack(new_faces), process=False)
    report = {
        "method": "cone from each loop's mean vertex (holes.cap_holes)",
        "capped": capped,
        "failed": failed,
        "insertion_hole": None if keep is None else loops[keep].summary(origin),
        "flaps": sum(1 for loop in capped if loop["flap"]),
    }
    return out, report


def _insertion_hole(loops: list[BoundaryLoop], point: np.ndarray | None) -> int | None:
    """Index of the loop the robot enters by (see :func:`cap_holes`), or None."""
    if point is None or not loops:
        return None
    distance = np.array([np.linalg.norm(loop.centre - point) for loop in loops])
    nearest = int(np.argmin(distance))
    return nearest if distance[nearest] <= 0.5 * loops[nearest].radius else None


def describe_caps(report: dict[str, Any], *, unit: float = 1e3) -> str:
    """One log line for a :func:`cap_holes` report (lengths times ``unit``: mm for metres)."""
    capped, failed, hole = report["capped"], report["failed"], report["insertion_hole"]
    parts = [f"capped {len(capped)} open boundary loops"]
    if capped:
        edges = [c["edges"] for c in capped]
        sizes = [c["diameter"] * unit for c in capped]
        near = min(c["distance"] for c in capped) * unit
        parts[0] += (
            f" ({report['flaps']} of them flap rims; {min(edges)}-{max(edges)} edges, "
            f"{min(sizes):.1f}-{max(sizes):.1f} mm across, the nearest {near:.0f} mm "
            "from the base)"
        )
    if hole is None:
        parts.append("no insertion hole at the base")
    else:
        parts.append(
            f"kept the insertion hole ({hole['edges']} edges, "
            f"{hole['diameter'] * unit:.1f} mm across)"
        )
    parts.append(f"{len(failed)} could not be capped (no area)")
    return "; ".join(parts)
