"""Typed, validated robot parameters and their YAML form (``conf/robot/*.yaml``).

:class:`RobotConfig` holds the physics parameters in SI units (m, kg, N, Pa, rad);
:class:`RobotSpec` is the schema of the YAML files (``angle_deg``/``turns`` per tendon,
``base: {position, rotation}``, ``mesh:``, ``solver:``), registered in Hydra's ConfigStore,
and :func:`robot_config` the one conversion from that form. Invalid values raise
``ValueError``/``TypeError`` naming the field, the value and the allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from omegaconf import MISSING, DictConfig, OmegaConf

from tdcr_mdn.config import build
from tdcr_mdn.robot.routing import Tendon, segment_bounds


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise TypeError(f"{name}={value!r}: expected a real number")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}={value!r}: must be finite")
    return value


def _positive(name: str, value: Any, unit: str) -> float:
    value = _real(name, value)
    if value <= 0.0:
        raise ValueError(f"{name}={value!r} {unit}: must be > 0")
    return value


def _non_negative(name: str, value: Any, unit: str) -> float:
    value = _real(name, value)
    if value < 0.0:
        raise ValueError(f"{name}={value!r} {unit}: must be >= 0")
    return value


def _vector(name: str, value: Any, n: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=object)
    if arr.shape != (n,):
        raise ValueError(f"{name}={value!r}: expected {n} numbers")
    return tuple(_real(f"{name}[{i}]", x) for i, x in enumerate(arr))


@dataclass(frozen=True)
class Disks:
    """Separator disks, rigidly fixed to the backbone.

    Attributes:
        count: number of disks (>= 0).
        radius: outer radius, m (> backbone radius).
        thickness: axial thickness, m (> 0).
        mass: mass of one disk, kg (>= 0), applied as a point load at its centre.
        arc_lengths: centres along the backbone, m, strictly increasing in (0, L];
            None places them evenly, ``s_k = k L / count`` (the last one at the tip).
    """

    count: int = 9
    radius: float = 0.010
    thickness: float = 0.002
    mass: float = 7.0e-4
    arc_lengths: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.count, bool) or not isinstance(self.count, int | np.integer):
            raise TypeError(f"disks.count={self.count!r}: expected an integer >= 0")
        if self.count < 0:
            raise ValueError(f"disks.count={self.count!r}: must be >= 0")
        object.__setattr__(self, "count", int(self.count))
        object.__setattr__(self, "radius", _positive("disks.radius", self.radius, "m"))
        object.__setattr__(self, "thickness", _positive("disks.thickness", self.thickness, "m"))
        object.__setattr__(self, "mass", _non_negative("disks.mass", self.mass, "kg"))
        if self.arc_lengths is not None:
            s = _vector("disks.arc_lengths", self.arc_lengths, self.count)
            object.__setattr__(self, "arc_lengths", s)


SOLVER_BACKENDS = ("compiled", "torch")


@dataclass(frozen=True)
class SolverSettings:
    """Numerical settings of the rod solver.

    Attributes:
        tolerance: a configuration counts as converged when its dimensionless residual
            (local equilibrium in strain units, tendon-length and complementarity errors
            relative to the length) is below this.
        max_iterations: Newton iterations / relaxation sweeps per solve.
        chunk_size: configurations solved together by the torch backend (0 = automatic,
            sized for the CPU cache).
        backend: ``compiled`` (each configuration solved in compiled scalar loops,
            configurations in parallel: ``robot.kernels``) or ``torch`` (batched tensor
            operations: ``robot.statics``, the reference it is tested against).
    """

    tolerance: float = 1e-9
    max_iterations: int = 200
    chunk_size: int = 0
    backend: str = "compiled"

    def __post_init__(self) -> None:
        tol = _positive("solver.tolerance", self.tolerance, "")
        if tol >= 1e-2:
            raise ValueError(f"solver.tolerance={tol!r}: must be in (0, 1e-2)")
        object.__setattr__(self, "tolerance", tol)
        for name in ("max_iterations", "chunk_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise TypeError(f"solver.{name}={value!r}: expected an integer")
            low = 1 if name == "max_iterations" else 0
            if value < low:
                raise ValueError(f"solver.{name}={value!r}: must be >= {low}")
            object.__setattr__(self, name, int(value))
        if self.backend not in SOLVER_BACKENDS:
            raise ValueError(f"solver.backend={self.backend!r}: allowed: {list(SOLVER_BACKENDS)}")


@dataclass(frozen=True)
class RobotConfig:
    """All parameters of a tendon-driven continuum robot.

    Its segments follow from the tendon ends: a segment is the stretch of backbone between
    consecutive distinct tendon ends (:attr:`segment_ends`).

    Attributes:
        length: backbone length L, m.
        backbone_radius: radius of the solid circular backbone, m.
        youngs_modulus: E, Pa.
        poisson_ratio: nu in (-1, 0.5); shear modulus G = E / (2 (1 + nu)).
        tendons: routing of each tendon, each ending at ``end`` in (0, length] m (None: the
            tip).
        density: backbone density, kg/m^3 (its weight is a distributed load).
        disks: separator disks (geometry of the body mesh, point masses).
        gravity: gravitational acceleration in the world frame, m/s^2; None or zeros: none.
        base_position: base origin in the world frame, m.
        base_rotation: 3x3 rotation of the base frame in the world frame (columns = base
            axes); the backbone leaves the base along the base's +z axis.
        displacement_limits: per tendon ``(low, high)`` in m (positive = pulled); a single
            pair applies to all tendons.
        tension_limit: largest admissible tendon tension, N.
        n_nodes: arc-length nodes S of the discretisation (>= 2, including base and tip).
        solver: numerical settings.
        mesh_circle_vertices: vertices per circle of the body mesh (>= 3).
        mesh_rings_per_segment: tube rings per solver segment of the body mesh (>= 1).
    """

    length: float
    backbone_radius: float
    youngs_modulus: float
    poisson_ratio: float
    tendons: tuple[Tendon, ...]
    density: float = 0.0
    disks: Disks | None = None
    gravity: tuple[float, float, float] | None = None
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_rotation: tuple[tuple[float, float, float], ...] = (
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
    )
    displacement_limits: tuple[tuple[float, float], ...] | tuple[float, float] = (-0.010, 0.040)
    tension_limit: float = 50.0
    n_nodes: int = 19
    solver: SolverSettings = field(default_factory=SolverSettings)
    mesh_circle_vertices: int = 16
    mesh_rings_per_segment: int = 2

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "length", _positive("length", self.length, "m"))
        set_(self, "backbone_radius", _positive("backbone_radius", self.backbone_radius, "m"))
        if self.backbone_radius >= self.length:
            raise ValueError(
                f"backbone_radius={self.backbone_radius!r} m: must be smaller than "
                f"length={self.length!r} m"
            )
        set_(self, "youngs_modulus", _positive("youngs_modulus", self.youngs_modulus, "Pa"))
        nu = _real("poisson_ratio", self.poisson_ratio)
        if not -1.0 < nu < 0.5:
            raise ValueError(f"poisson_ratio={nu!r}: must be in (-1, 0.5)")
        set_(self, "poisson_ratio", nu)
        tendons = tuple(self.tendons)
        if not tendons:
            raise ValueError("tendons=(): at least one tendon is required")
        for i, t in enumerate(tendons):
            if not isinstance(t, Tendon):
                raise TypeError(f"tendons[{i}]={t!r}: expected a Tendon")
        set_(self, "tendons", tendons)
        set_(self, "density", _non_negative("density", self.density, "kg/m^3"))
        disks = self.disks
        if disks is not None:
            if not isinstance(disks, Disks):
                raise TypeError(f"disks={disks!r}: expected a Disks or None")
            if disks.count and disks.radius <= self.backbone_radius:
                raise ValueError(
                    f"disks.radius={disks.radius!r} m: must exceed backbone_radius="
                    f"{self.backbone_radius!r} m"
                )
            if disks.arc_lengths is not None:
                s = np.asarray(disks.arc_lengths)
                if s.size and (s[0] <= 0.0 or s[-1] > self.length or np.any(np.diff(s) <= 0)):
                    raise ValueError(
                        f"disks.arc_lengths={disks.arc_lengths!r}: must increase strictly "
                        f"within (0, length={self.length!r}] m"
                    )
        set_(self, "tendons", _placed_tendons(tendons, self.length, disks))
        if self.gravity is not None:
            set_(self, "gravity", _vector("gravity", self.gravity, 3))
        set_(self, "base_position", _vector("base_position", self.base_position, 3))
        rot = np.asarray(self.base_rotation, dtype=float)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise ValueError(f"base_rotation={self.base_rotation!r}: expected a finite 3x3 matrix")
        if np.abs(rot.T @ rot - np.eye(3)).max() > 1e-9 or np.linalg.det(rot) < 0:
            raise ValueError(
                f"base_rotation={self.base_rotation!r}: must be a rotation matrix "
                "(orthonormal to 1e-9, determinant +1)"
            )
        set_(self, "base_rotation", tuple(tuple(float(x) for x in row) for row in rot))
        set_(self, "displacement_limits", self._limits(self.displacement_limits, len(tendons)))
        set_(self, "tension_limit", _positive("tension_limit", self.tension_limit, "N"))
        n = self.n_nodes
        if isinstance(n, bool) or not isinstance(n, int | np.integer):
            raise TypeError(f"n_nodes={n!r}: expected an integer >= 2")
        if n < 2:
            raise ValueError(f"n_nodes={n!r}: must be >= 2")
        set_(self, "n_nodes", int(n))
        for name, low in (("mesh_circle_vertices", 3), ("mesh_rings_per_segment", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise TypeError(f"{name}={value!r}: expected an integer >= {low}")
            if value < low:
                raise ValueError(f"{name}={value!r}: must be >= {low}")
            set_(self, name, int(value))
        if not isinstance(self.solver, SolverSettings):
            raise TypeError(f"solver={self.solver!r}: expected SolverSettings")

    @staticmethod
    def _limits(value: Any, n_tendons: int) -> tuple[tuple[float, float], ...]:
        arr = np.asarray(value, dtype=object)
        if arr.shape == (2,):
            arr = np.stack([arr] * n_tendons)
        if arr.shape != (n_tendons, 2):
            raise ValueError(
                f"displacement_limits={value!r}: expected (low, high) or {n_tendons} such pairs"
            )
        out = []
        for i, (lo, hi) in enumerate(arr):
            lo = _real(f"displacement_limits[{i}][0]", lo)
            hi = _real(f"displacement_limits[{i}][1]", hi)
            if not lo < hi:
                raise ValueError(f"displacement_limits[{i}]=({lo!r}, {hi!r}) m: need low < high")
            out.append((lo, hi))
        return tuple(out)

    @property
    def segment_ends(self) -> tuple[float, ...]:
        """Arc lengths (m) where the segments end: the distinct tendon ends, increasing
        (the last is the tip when a tendon runs to it)."""
        return tuple(sorted({t.end_on(self.length) for t in self.tendons}))

    # ------------------------------------------------------------- conversion
    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-serialisable dict in SI units (tendons as ``offset/angle/twist``,
        and ``end`` for a tendon that ends before the tip)."""
        d = asdict(self)
        d["tendons"] = [_tendon_dict(t) for t in self.tendons]
        d["base"] = {"position": list(d.pop("base_position")), "rotation": d.pop("base_rotation")}
        d["mesh"] = {
            "circle_vertices": d.pop("mesh_circle_vertices"),
            "rings_per_segment": d.pop("mesh_rings_per_segment"),
        }
        return _lists(d)


def _placed_tendons(
    tendons: tuple[Tendon, ...], length: float, disks: Disks | None
) -> tuple[Tendon, ...]:
    """``tendons`` checked against the backbone (``length`` m) and the disks; a tendon
    ending at the tip is written one way (end None), so equal robots compare equal."""
    for i, t in enumerate(tendons):
        if t.end is not None and not 0.0 < t.end <= length:
            raise ValueError(
                f"tendons[{i}].end={t.end!r} m: must be in (0, length={length!r}] m "
                "(or None: the tip)"
            )
        if disks is not None and disks.count and t.offset >= disks.radius:
            raise ValueError(
                f"tendons[{i}].offset={t.offset!r} m: must be inside the disks "
                f"(radius {disks.radius!r} m)"
            )
    return tuple(replace(t, end=None) if t.end == length else t for t in tendons)


def _tendon_dict(tendon: Tendon) -> dict[str, Any]:
    """A tendon's fields; ``end`` only where set (the dict of a tendon to the tip, and so
    the records keyed by it, are those from before tendons could end early)."""
    d = asdict(tendon)
    if d["end"] is None:
        del d["end"]
    return d


def _lists(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _lists(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_lists(y) for y in x]
    return x


# ---------------------------------------------------------------------- the YAML form
@dataclass
class TendonSpec:
    """One tendon as ``conf/robot/*.yaml`` writes it.

    Attributes:
        offset: distance from the backbone axis, m (required).
        angle_deg: angle of the tendon at the base, degrees (or ``angle``, rad).
        turns: helix turns over the length (or ``twist``, rad/m); unset: straight.
        angle: angle at the base, rad (the SI form of :meth:`RobotConfig.to_dict`).
        twist: helix rate, rad/m (the SI form).
        end: arc length where the tendon terminates, m, in (0, length]; unset: the tip.
    """

    offset: float | None = None
    angle_deg: float | None = None
    turns: float | None = None
    angle: float | None = None
    twist: float | None = None
    end: float | None = None

    def to_tendon(self, index: int, length: float) -> Tendon:
        """The routing of tendon ``index`` of a robot of ``length`` m."""
        where = f"tendons[{index}]"
        if self.offset is None:
            raise ValueError(f"{where}: missing 'offset' (m)")
        if self.angle is not None and self.angle_deg is not None:
            raise ValueError(f"{where}: give either 'angle' (rad) or 'angle_deg', not both")
        if self.twist is not None and self.turns is not None:
            raise ValueError(f"{where}: give either 'twist' (rad/m) or 'turns', not both")
        angle = math.radians(self.angle_deg) if self.angle_deg is not None else self.angle
        twist = 2.0 * math.pi * self.turns / length if self.turns is not None else self.twist
        if self.end is not None:
            end = _real(f"{where}.end", self.end)
            if not 0.0 < end <= length:
                raise ValueError(
                    f"{where}.end={end!r} m: must be in (0, length={length!r}] m "
                    "(or unset: the tip)"
                )
        return Tendon(offset=self.offset, angle=angle or 0.0, twist=twist or 0.0, end=self.end)


@dataclass
class DiskSegmentSpec:
    """The disks of one segment (an entry of ``disks.per_segment``).

    Attributes:
        count: disks on the segment (>= 0), the first ``spacing`` after its start.
        spacing: distance between consecutive disks, m; unset: the segment's length over
            ``count``, so the last disk sits at the segment's end.
    """

    count: int = MISSING
    spacing: float | None = None


@dataclass
class DisksSpec:
    """The ``disks:`` block; the fields of :class:`Disks`, or the disks segment by segment.

    ``per_segment`` (one entry per segment, proximal first; the segments are the stretches
    between the base, the distinct tendon ends and the tip) replaces ``count`` and
    ``arc_lengths``: disk k of a segment starting at ``s0`` sits at ``s0 + k spacing``.
    """

    count: int | None = None  # unset: Disks.count, or the sum over per_segment
    radius: float = Disks.radius
    thickness: float = Disks.thickness
    mass: float = Disks.mass
    arc_lengths: tuple[float, ...] | None = None
    per_segment: tuple[DiskSegmentSpec, ...] | None = None

    def __post_init__(self) -> None:
        if self.arc_lengths is not None:
            self.arc_lengths = tuple(self.arc_lengths)
        if self.per_segment is not None:
            self.per_segment = tuple(self.per_segment)

    def to_disks(self, length: float, tendons: tuple[Tendon, ...]) -> Disks:
        """The :class:`Disks` of a robot of ``length`` m with these ``tendons``."""
        fields = {"radius": self.radius, "thickness": self.thickness, "mass": self.mass}
        if self.per_segment is None:
            count = Disks.count if self.count is None else self.count
            return Disks(count=count, arc_lengths=self.arc_lengths, **fields)
        if self.arc_lengths is not None or self.count is not None:
            raise ValueError(
                "disks.per_segment is given: leave disks.count and disks.arc_lengths unset "
                "(the segments' disks define them)"
            )
        bounds = segment_bounds(tendons, length)
        if len(self.per_segment) != len(bounds) - 1:
            raise ValueError(
                f"disks.per_segment has {len(self.per_segment)} entries: the tendon ends "
                f"make {len(bounds) - 1} segments (ends {bounds[1:]} m)"
            )
        arcs: list[float] = []
        for j, (seg, s0, s1) in enumerate(
            zip(self.per_segment, bounds[:-1], bounds[1:], strict=True)
        ):
            arcs.extend(_segment_disks(f"disks.per_segment[{j}]", seg, s0, s1))
        return Disks(count=len(arcs), arc_lengths=tuple(arcs), **fields)


def _segment_disks(where: str, seg: DiskSegmentSpec, s0: float, s1: float) -> list[float]:
    """Arc lengths (m) of the disks of the segment ``[s0, s1]`` that ``seg`` describes."""
    count = seg.count
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise ValueError(f"{where}.count={count!r}: must be an integer >= 0")
    if count == 0:
        return []
    spacing = (s1 - s0) / count if seg.spacing is None else seg.spacing
    spacing = _positive(f"{where}.spacing", spacing, "m")
    last = s0 + count * spacing
    if last > s1 * (1.0 + 1e-9):
        raise ValueError(
            f"{where}: {count} disks {spacing!r} m apart end at {last!r} m, beyond the "
            f"segment's end {s1!r} m (segment [{s0!r}, {s1!r}] m)"
        )
    return [min(s0 + k * spacing, s1) for k in range(1, count + 1)]


@dataclass
class SolverSpec:
    """The ``solver:`` block; the fields of :class:`SolverSettings`."""

    tolerance: float = SolverSettings.tolerance
    max_iterations: int = SolverSettings.max_iterations
    chunk_size: int = SolverSettings.chunk_size
    backend: str = SolverSettings.backend


def _identity() -> list[list[float]]:
    return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


@dataclass
class BaseSpec:
    """The ``base:`` block: the base frame in the world.

    Attributes:
        position: base origin, m (three numbers).
        rotation: 3x3 rotation, rows of three numbers (columns = base axes).
    """

    position: tuple[float, ...] = (0.0, 0.0, 0.0)
    rotation: Any = field(default_factory=_identity)  # a 3x3 nested list, checked by RobotConfig

    def __post_init__(self) -> None:
        self.position = tuple(self.position)


@dataclass
class MeshSpec:
    """The ``mesh:`` block: resolution of the body mesh."""

    circle_vertices: int = RobotConfig.mesh_circle_vertices
    rings_per_segment: int = RobotConfig.mesh_rings_per_segment


@dataclass
class RobotSpec:
    """The schema of ``conf/robot/*.yaml`` (registered as ``robot/schema``).

    The YAML form of :class:`RobotConfig`: tendons as :class:`TendonSpec` (``angle_deg`` and
    ``turns`` or their SI forms), the base as ``base: {position, rotation}``, the mesh
    resolution under ``mesh:``, the solver settings under ``solver:``. :meth:`to_config`
    turns it into the validated :class:`RobotConfig`.

    Attributes:
        name: label of the robot (recorded with data sets and models).
        description: free text.
        displacement_limits: ``[low, high]`` m for every tendon, or one such pair per tendon.
        The other fields are those of :class:`RobotConfig`.
    """

    name: str | None = None
    description: str | None = None
    length: float = MISSING
    backbone_radius: float = MISSING
    youngs_modulus: float = MISSING
    poisson_ratio: float = MISSING
    density: float = RobotConfig.density
    disks: DisksSpec | None = None
    tendons: tuple[TendonSpec, ...] = MISSING
    displacement_limits: Any = RobotConfig.displacement_limits  # a pair or T pairs
    tension_limit: float = RobotConfig.tension_limit
    base: BaseSpec = field(default_factory=BaseSpec)
    gravity: tuple[float, ...] | None = None
    n_nodes: int = RobotConfig.n_nodes
    solver: SolverSpec = field(default_factory=SolverSpec)
    mesh: MeshSpec = field(default_factory=MeshSpec)

    def __post_init__(self) -> None:
        self.tendons = tuple(self.tendons)
        if self.gravity is not None:
            self.gravity = tuple(self.gravity)

    def to_config(self) -> RobotConfig:
        """The validated physics parameters (SI units)."""
        length = _positive("length", self.length, "m")
        tendons = tuple(t.to_tendon(i, length) for i, t in enumerate(self.tendons))
        disks = None if self.disks is None else self.disks.to_disks(length, tendons)
        return RobotConfig(
            length=length,
            backbone_radius=self.backbone_radius,
            youngs_modulus=self.youngs_modulus,
            poisson_ratio=self.poisson_ratio,
            tendons=tendons,
            density=self.density,
            disks=disks,
            gravity=self.gravity,
            base_position=self.base.position,
            base_rotation=self.base.rotation,
            displacement_limits=self.displacement_limits,
            tension_limit=self.tension_limit,
            n_nodes=self.n_nodes,
            solver=SolverSettings(**asdict(self.solver)),
            mesh_circle_vertices=self.mesh.circle_vertices,
            mesh_rings_per_segment=self.mesh.rings_per_segment,
        )


def robot_config(values: Any) -> RobotConfig:
    """The :class:`RobotConfig` of a robot mapping in the YAML form (DictConfig or dict).

    Unknown keys and values of the wrong type raise ValueError naming ``robot.<key>``;
    non-physical values raise naming the field, the value and the allowed range.
    """
    if isinstance(values, DictConfig):
        values = OmegaConf.to_container(values, resolve=True)
    if isinstance(values, Mapping) and "defaults" in values:
        # a group file read with OmegaConf.load, not composed: its defaults list names the
        # schema and is no robot parameter
        values = {k: v for k, v in values.items() if k != "defaults"}
    return build(RobotSpec, values, field="robot").to_config()
