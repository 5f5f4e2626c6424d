"""Planning environments: a triangle mesh, the robot's base pose in it, a free-space rule.

An :class:`Environment` holds the mesh *in the robot-base frame* (metres), so the
robot's shapes and the predicted mixtures, which live in that frame, are compared
with it directly. Three free-space rules:

``"cavity"``
    The mesh is closed (watertight, possibly several disjoint closed bodies: the
    chamber wall and obstacles floating inside it). A point is free when it is
    inside by ray parity and not on the surface.
``"outside"``
    The mesh is a closed (watertight) obstacle, or several, in open space. A point
    is free when it is outside by ray parity and not on the surface.
``"soup"``
    Any triangle soup (open meshes with an insertion hole, pieces with gaps).
    "Inside" cannot be decided, so every point off the surface is free and what
    the robot must not do is *cross* a surface: motions are checked with
    :meth:`Environment.segments_cross`. Holes in the surface would let motions leak
    through it; ``from_mesh(..., cap_holes=True)`` caps all but the insertion hole
    (:mod:`tdcr_mdn.planning.holes`).

Under every rule a motion between two free points is free only when it crosses no
triangle (under the closed rules, crossing the surface is the only way to leave).

Point queries use open3d's ``RaycastingScene`` (float32 inside open3d, i.e. about
1e-7 relative precision); the collision bound uses the float64 triangles.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
import trimesh

from tdcr_mdn.planning.holes import cap_holes as cap_mesh_holes
from tdcr_mdn.planning.holes import describe_caps

log = logging.getLogger(__name__)

FREE_SPACE_RULES = ("cavity", "outside", "soup", "auto")
CLOSED_RULES = ("cavity", "outside")  # free space decided by ray parity (needs watertight)
ROBOT_LENGTH = 0.2  # m, the reference robot; sets the plausible size of an environment


def base_pose_matrix(base_pose: Any = None) -> np.ndarray:
    """The robot base pose as a 4x4 homogeneous matrix in the mesh frame.

    Args:
        base_pose: ``None`` (identity: base at the mesh origin pointing along +z), a
            ``[4, 4]`` rigid transform, or a mapping with ``position`` ``[3]`` (mesh
            units), ``direction`` ``[3]`` (insertion direction, the robot's +z; any
            length) and optional ``roll`` (rad, about the direction). With ``roll = 0``
            the base x axis is the mesh x axis projected orthogonally to the direction
            (the mesh y axis when the direction is within 1 degree of x).

    Returns:
        ``[4, 4]`` float64 matrix ``T`` with ``x_mesh = R x_base + p``.
    """
    if base_pose is None:
        return np.eye(4)
    if isinstance(base_pose, Mapping):
        unknown = set(base_pose) - {"position", "direction", "roll"}
        if unknown:
            raise ValueError(
                f"base_pose: unknown keys {sorted(unknown)}; allowed are position, direction, roll"
            )
        position = _vector("base_pose.position", base_pose.get("position", (0.0, 0.0, 0.0)))
        direction = _vector("base_pose.direction", base_pose.get("direction", (0.0, 0.0, 1.0)))
        roll = float(base_pose.get("roll", 0.0))
        norm = np.linalg.norm(direction)
        if not norm > 0:
            raise ValueError(f"base_pose.direction={direction.tolist()} must be non-zero")
        z = direction / norm
        ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < np.cos(np.radians(1.0)) else np.eye(3)[1]
        x = ref - (ref @ z) * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        x, y = np.cos(roll) * x + np.sin(roll) * y, -np.sin(roll) * x + np.cos(roll) * y
        pose = np.eye(4)
        pose[:3, :3] = np.column_stack([x, y, z])
        pose[:3, 3] = position
        return pose
    pose = np.asarray(base_pose, dtype=np.float64)
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise ValueError(
            f"base_pose: expected a finite 4x4 matrix or a mapping with position/direction/roll, "
            f"got shape {pose.shape}"
        )
    r = pose[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise ValueError("base_pose: the 3x3 block must be a rotation (orthonormal, det +1)")
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"base_pose: last row must be [0, 0, 0, 1], got {pose[3].tolist()}")
    return pose


def _vector(name: str, value: Any) -> np.ndarray:
    v = np.asarray(list(value), dtype=np.float64)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"{name}={list(value)!r}: expected 3 finite numbers")
    return v


def _as_points(name: str, points: Any) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected shape [N, 3], got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return p


def load_mesh(mesh_or_path: trimesh.Trimesh | str | os.PathLike[str]) -> trimesh.Trimesh:
    """Read a mesh file (STL, OBJ, PLY, ...) or copy a ``trimesh.Trimesh``, unprocessed."""
    if isinstance(mesh_or_path, trimesh.Trimesh):
        return trimesh.Trimesh(
            vertices=np.array(mesh_or_path.vertices, dtype=np.float64),
            faces=np.array(mesh_or_path.faces, dtype=np.int64),
            process=False,
        )
    if not isinstance(mesh_or_path, str | os.PathLike):
        raise TypeError(
            f"mesh_or_path: expected a trimesh.Trimesh or a file path, "
            f"got {type(mesh_or_path).__name__}"
        )
    path = Path(mesh_or_path)
    if not path.is_file():
        raise FileNotFoundError(f"env mesh file not found: {path}")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ValueError(f"env mesh file {path}: cannot be read as a mesh ({err})") from err
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"env mesh file {path}: no triangles found")
    return loaded


def repair_mesh(mesh: trimesh.Trimesh, *, name: str = "mesh") -> trimesh.Trimesh:
    """Validate a mesh and repair what can be repaired without guessing, logging each repair.

    Errors (ValueError): no triangles; non-finite vertex coordinates; face indices out
    of range. Logged repairs: merged duplicate vertices, removed degenerate (zero-area)
    and duplicate triangles, removed unreferenced vertices.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if faces.size == 0:
        raise ValueError(f"{name}: the mesh has no triangles")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"{name}: faces must have shape [F, 3], got {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(
            f"{name}: face indices must lie in [0, {len(vertices) - 1}], "
            f"got [{faces.min()}, {faces.max()}]"
        )
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise ValueError(
            f"{name}: {int(bad.sum())} of {len(vertices)} vertices have NaN or inf coordinates "
            f"(first index {int(np.flatnonzero(bad)[0])}); fix the mesh file"
        )
    out = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    n_vertices = len(out.vertices)
    out.merge_vertices()
    if len(out.vertices) != n_vertices:
        log.info("%s: merged %d duplicate vertices", name, n_vertices - len(out.vertices))
    keep = out.nondegenerate_faces()
    if not keep.all():
        log.warning("%s: removed %d degenerate (zero-area) triangles", name, int((~keep).sum()))
        out.update_faces(keep)
    n_faces = len(out.faces)
    unique = out.unique_faces()
    if len(out.faces) - int(unique.sum()) > 0:
        log.warning("%s: removed %d duplicate triangles", name, n_faces - int(unique.sum()))
        out.update_faces(unique)
    if len(out.faces) == 0:
        raise ValueError(f"{name}: no triangles left after removing degenerate ones")
    n_vertices = len(out.vertices)
    out.remove_unreferenced_vertices()
    if len(out.vertices) != n_vertices:
        log.info("%s: removed %d unreferenced vertices", name, n_vertices - len(out.vertices))
    return out


class Environment:
    """A triangle mesh in the robot-base frame with a free-space rule.

    Build with :meth:`from_mesh` (validation, repair, scaling, base pose) or
    :func:`tdcr_mdn.planning.make_cavity`.

    Attributes:
        mesh: ``trimesh.Trimesh`` in the robot-base frame, metres.
        triangles: ``[F, 3, 3]`` float64, the same triangles.
        free_space: ``"cavity"``, ``"outside"`` or ``"soup"`` (see the module docstring).
        base_pose: ``[4, 4]`` the base pose in the (scaled) mesh frame.
        scale: factor applied to the mesh about the insertion point.
        name: label for logs and reports.
        info: free-form facts about the environment (e.g. obstacle centres of a cavity,
            ``holes``: the :func:`tdcr_mdn.planning.holes.cap_holes` report of a mesh
            whose holes were capped).
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        *,
        free_space: str,
        base_pose: np.ndarray | None = None,
        scale: float = 1.0,
        name: str = "env",
        info: Mapping[str, Any] | None = None,
    ) -> None:
        allowed = (*CLOSED_RULES, "soup")
        if free_space not in allowed:
            raise ValueError(f"free_space={free_space!r}: allowed are {allowed}")
        if free_space in CLOSED_RULES and not mesh.is_watertight:
            what = "a closed obstacle" if free_space == "outside" else "a closed cavity"
            raise ValueError(
                f"{name}: free_space={free_space!r} needs a watertight mesh ({what}); this "
                f"one is not: {_open_edge_count(mesh)} edges do not have exactly two "
                "triangles (holes, gaps or non-manifold edges): repair the mesh, try "
                "cap_holes=True, or use free_space='soup'"
            )
        self.mesh = mesh
        self.free_space = free_space
        self.base_pose = np.eye(4) if base_pose is None else np.asarray(base_pose, np.float64)
        self.scale = float(scale)
        self.name = name
        self.info = dict(info or {})
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        self.triangles = self.vertices[self.faces]
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(self.vertices.astype(np.float32)),
            o3d.core.Tensor(self.faces.astype(np.uint32)),
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_mesh(
        cls,
        mesh_or_path: trimesh.Trimesh | str | os.PathLike[str],
        *,
        base_pose: Any = None,
        free_space: str = "auto",
        scale: float = 1.0,
        extent_limits: Sequence[float] = (1e-3, 10.0),
        check_base: bool = True,
        cap_holes: bool = False,
        name: str | None = None,
    ) -> Environment:
        """Load, validate and repair a mesh and express it in the robot-base frame.

        Args:
            mesh_or_path: a ``trimesh.Trimesh`` or a mesh file (STL, OBJ, PLY, ...).
            base_pose: the robot's base in the mesh file's frame and units, see
                :func:`base_pose_matrix` (``None``: mesh origin, pointing along +z).
            free_space: ``"cavity"`` (closed mesh, free = inside), ``"outside"``
                (closed obstacle, free = outside), ``"soup"`` (free = off the surface,
                motions must not cross it) or ``"auto"`` (cavity if the repaired mesh
                is watertight, else soup).
            scale: factor applied about the insertion point (base position); use it for
                units (0.001 for a mesh in millimetres) and to fit the robot.
            extent_limits: allowed ``(min, max)`` largest bounding-box side after
                scaling, metres; outside it the units are almost certainly wrong.
            check_base: require the base position to be in free space.
            cap_holes: cap every open boundary loop but the insertion hole (the loop
                the base sits in), see :mod:`tdcr_mdn.planning.holes`; the report
                goes to ``info["holes"]`` and the log. Before ``free_space="auto"`` is
                resolved, so a closed mesh with capped holes counts as closed.
            name: label for messages (default: the file name).

        Returns:
            The environment (mesh in the robot-base frame, metres).

        Raises:
            ValueError: empty mesh, NaN vertices, implausible extent, a cavity or an
                obstacle that is not watertight, a base outside free space, bad arguments.
        """
        if name is None:
            name = (
                Path(mesh_or_path).name if isinstance(mesh_or_path, str | os.PathLike) else "mesh"
            )
        if free_space not in FREE_SPACE_RULES:
            raise ValueError(f"free_space={free_space!r}: allowed are {FREE_SPACE_RULES}")
        scale = float(scale)
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"env.scale={scale}: must be a positive finite number")
        mesh = repair_mesh(load_mesh(mesh_or_path), name=name)
        pose = base_pose_matrix(base_pose)
        rotation, position = pose[:3, :3], pose[:3, 3]
        vertices = position + scale * (np.asarray(mesh.vertices) - position)

        _check_extent(name, vertices, scale, extent_limits)
        base_vertices = (vertices - position) @ rotation  # R^T (v - p), row-vector form
        base_mesh = trimesh.Trimesh(vertices=base_vertices, faces=mesh.faces, process=False)
        info = {}
        if cap_holes:
            base_mesh, info["holes"] = cap_mesh_holes(base_mesh, insertion_point=np.zeros(3))
            log.info("%s: %s", name, describe_caps(info["holes"]))
        if free_space == "auto":
            free_space = "cavity" if base_mesh.is_watertight else "soup"
            log.info("%s: free_space='auto' resolved to %r", name, free_space)
        env = cls(
            base_mesh,
            free_space=free_space,
            base_pose=pose.copy(),
            scale=scale,
            name=name,
            info=info,
        )
        if check_base:
            env.check_base()
        return env

    def check_base(self) -> None:
        """Raise ValueError when the robot base (the base-frame origin) is not in free space."""
        origin = np.zeros((1, 3))
        clearance = float(self.clearance(origin)[0])
        if not self.is_free(origin)[0]:
            if clearance < 1e-9:
                where = "on the surface"
            elif self.free_space == "outside":
                where = "inside the obstacle"
            else:
                where = "outside the cavity (free_space='outside' if the mesh is an obstacle)"
            raise ValueError(
                f"{self.name}: the robot base (env.base_pose position) is {where} "
                f"(clearance {clearance:.3g} m, free_space={self.free_space!r}); "
                "move env.base_pose into free space"
            )

    # ------------------------------------------------------------------ queries
    @property
    def is_closed(self) -> bool:
        """True when containment decides free space ("cavity", "outside"): see :meth:`inside`."""
        return self.free_space in CLOSED_RULES

    @property
    def n_triangles(self) -> int:
        return len(self.faces)

    def clearance(self, points: Any) -> np.ndarray:
        """Unsigned distance to the surface. ``points [N, 3]`` m -> ``[N]`` m."""
        p = _as_points("points", points)
        d = self._scene.compute_distance(o3d.core.Tensor(p.astype(np.float32)))
        return d.numpy().astype(np.float64)

    def closest_points(self, points: Any) -> np.ndarray:
        """Closest surface point. ``points [N, 3]`` m -> ``[N, 3]`` m."""
        p = _as_points("points", points)
        out = self._scene.compute_closest_points(o3d.core.Tensor(p.astype(np.float32)))
        return out["points"].numpy().astype(np.float64)

    def contains(self, points: Any) -> np.ndarray:
        """Inside the closed surface by ray parity (3 rays, majority vote). ``[N, 3]`` -> ``[N]``.

        Meaningful for closed meshes only; for a chamber with floating obstacles it is
        True in the chamber and outside the obstacles.
        """
        p = _as_points("points", points)
        occ = self._scene.compute_occupancy(o3d.core.Tensor(p.astype(np.float32)), nsamples=3)
        return occ.numpy().astype(bool)

    def inside(self, points: Any) -> np.ndarray:
        """On the free side of the closed surface. ``points [N, 3]`` m -> bool ``[N]``.

        "cavity": :meth:`contains`; "outside": not :meth:`contains`; "soup": True (no
        side can be decided). The surface itself counts on either side: use
        :meth:`is_free` for a margin.
        """
        if self.free_space == "outside":
            return ~self.contains(points)
        if self.free_space == "cavity":
            return self.contains(points)
        return np.ones(len(_as_points("points", points)), dtype=bool)

    def is_free(self, points: Any, clearance: float = 0.0) -> np.ndarray:
        """Free-space test with a margin. ``points [N, 3]`` m -> bool ``[N]``.

        A point is free when its distance to the surface exceeds ``clearance`` (m) and,
        under a closed rule, it is on the free side (:meth:`inside`).
        """
        p = _as_points("points", points)
        if not clearance >= 0:
            raise ValueError(f"clearance={clearance}: must be >= 0 (metres)")
        free = self.clearance(p) > clearance
        if self.is_closed:
            free &= self.inside(p)
        return free

    def segments_cross(self, starts: Any, ends: Any) -> np.ndarray:
        """Whether each segment touches the surface. ``[N, 3]``, ``[N, 3]`` m -> bool ``[N]``."""
        a = _as_points("starts", starts)
        b = _as_points("ends", ends)
        if a.shape != b.shape:
            raise ValueError(f"starts {a.shape} and ends {b.shape} must have the same shape")
        rays = np.concatenate([a, b - a], axis=1).astype(np.float32)
        t_hit = self._scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        moving = np.linalg.norm(b - a, axis=1) > 0
        return moving & (t_hit <= 1.0)

    def path_is_free(self, points: Any, clearance: float = 0.0) -> bool:
        """A polyline ``[N, 3]`` m is free: every vertex free (with margin), no segment crossing."""
        p = _as_points("points", points)
        if not self.is_free(p, clearance).all():
            return False
        return not bool(self.segments_cross(p[:-1], p[1:]).any()) if len(p) > 1 else True

    def to_mesh_frame(self, points: Any) -> np.ndarray:
        """Base-frame points ``[N, 3]`` m -> the input mesh file's frame and units."""
        p = _as_points("points", points)
        rotation, position = self.base_pose[:3, :3], self.base_pose[:3, 3]
        return position + (p @ rotation.T) / self.scale

    def __repr__(self) -> str:
        return (
            f"Environment(name={self.name!r}, free_space={self.free_space!r}, "
            f"triangles={self.n_triangles}, scale={self.scale})"
        )


def load_environment(
    path: str | os.PathLike[str],
    *,
    scale: float = 1.0,
    base_pose: Any = None,
    free_space: str = "auto",
    extent_limits: Sequence[float] = (1e-3, 10.0),
    cap_holes: bool = False,
    name: str | None = None,
) -> Environment:
    """Hydra-friendly factory (``conf/env/mesh.yaml``): :meth:`Environment.from_mesh` of a file."""
    return Environment.from_mesh(
        path,
        base_pose=base_pose,
        free_space=free_space,
        scale=scale,
        extent_limits=extent_limits,
        cap_holes=cap_holes,
        name=name,
    )


def _check_extent(
    name: str, vertices: np.ndarray, scale: float, extent_limits: Sequence[float]
) -> None:
    """Raise ValueError when the scaled mesh's largest side is implausible for the robot."""
    lo, hi = (float(v) for v in extent_limits)
    extent = float(np.ptp(vertices, axis=0).max())
    if lo <= extent <= hi:
        return
    if hi < extent <= 1e3 * hi:
        hint = "a mesh in millimetres needs env.scale=0.001"
    elif extent > hi:
        hint = f"try env.scale={10.0 ** -np.ceil(np.log10(extent / hi)):g}"
    else:
        hint = f"try env.scale={10.0 ** np.ceil(np.log10(lo / extent)):g}"
    raise ValueError(
        f"{name}: largest extent after env.scale={scale} is {extent:.4g} m, outside "
        f"[{lo}, {hi}] m for a {ROBOT_LENGTH} m robot: the mesh units are probably "
        f"wrong; set env.scale to convert them to metres ({hint})"
    )


def _open_edge_count(mesh: trimesh.Trimesh) -> int:
    """Edges that do not have exactly two triangles."""
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return int((counts != 2).sum())
