"""Typed, validated robot parameters (the schema of ``conf/robot/*.yaml``).

Every value is SI (m, kg, N, Pa, rad) except where a key says otherwise (``angle_deg``,
``turns`` in the YAML file). Invalid values raise ``ValueError``/``TypeError`` naming the
field, the value and the allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from tdcr_mdn.robot.routing import Tendon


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


@dataclass(frozen=True)
class SolverSettings:
    """Numerical settings of the rod solver.

    Attributes:
        tolerance: a configuration counts as converged when its dimensionless residual
            (local equilibrium in strain units, tendon-length and complementarity errors
            relative to the length) is below this.
        max_iterations: Newton iterations / relaxation sweeps per solve.
        chunk_size: configurations solved together (0 = automatic, sized for the CPU cache).
    """

    tolerance: float = 1e-9
    max_iterations: int = 200
    chunk_size: int = 0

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


@dataclass(frozen=True)
class RobotConfig:
    """All parameters of a single-segment tendon-driven continuum robot.

    Attributes:
        length: backbone length L, m.
        backbone_radius: radius of the solid circular backbone, m.
        youngs_modulus: E, Pa.
        poisson_ratio: nu in (-1, 0.5); shear modulus G = E / (2 (1 + nu)).
        tendons: routing of each tendon.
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
        for i, t in enumerate(tendons):
            if disks is not None and disks.count and t.offset >= disks.radius:
                raise ValueError(
                    f"tendons[{i}].offset={t.offset!r} m: must be inside the disks "
                    f"(radius {disks.radius!r} m)"
                )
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

    # ------------------------------------------------------------- conversion
    @classmethod
    def from_mapping(cls, cfg: Mapping[str, Any]) -> RobotConfig:
        """Build from a YAML-style mapping (``conf/robot/*.yaml``, DictConfig or dict).

        Tendons are given as ``{offset, angle_deg, turns}`` (``turns``: helix turns over the
        length) or in SI as ``{offset, angle, twist}`` (rad, rad/m); the base as
        ``base: {position, rotation}``; the solver settings under ``solver``.
        """
        try:
            from omegaconf import DictConfig, ListConfig, OmegaConf

            if isinstance(cfg, DictConfig | ListConfig):
                cfg = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
        except ImportError:  # pragma: no cover - omegaconf is a dependency
            pass
        if not isinstance(cfg, Mapping):
            raise TypeError(f"robot config={cfg!r}: expected a mapping")
        cfg = dict(cfg)
        cfg.pop("name", None)
        cfg.pop("description", None)
        known = {
            "length",
            "backbone_radius",
            "youngs_modulus",
            "poisson_ratio",
            "tendons",
            "density",
            "disks",
            "gravity",
            "base",
            "displacement_limits",
            "tension_limit",
            "n_nodes",
            "solver",
            "mesh",
        }
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise ValueError(f"robot config: unknown keys {unknown}; allowed: {sorted(known)}")
        for key in ("length", "backbone_radius", "youngs_modulus", "poisson_ratio", "tendons"):
            if key not in cfg:
                raise ValueError(f"robot config: missing required key {key!r}")
        length = _positive("length", cfg["length"], "m")
        if not isinstance(cfg["tendons"], Sequence) or isinstance(cfg["tendons"], str):
            raise TypeError(f"tendons={cfg['tendons']!r}: expected a list of tendon mappings")
        cfg["tendons"] = tuple(
            _tendon_from_mapping(i, t, length) for i, t in enumerate(cfg["tendons"])
        )
        if cfg.get("disks") is not None:
            d = dict(cfg["disks"])
            bad = sorted(set(d) - {"count", "radius", "thickness", "mass", "arc_lengths"})
            if bad:
                raise ValueError(f"disks: unknown keys {bad}")
            if d.get("arc_lengths") is not None:
                d["arc_lengths"] = tuple(d["arc_lengths"])
            cfg["disks"] = Disks(**d)
        base = cfg.pop("base", None) or {}
        bad = sorted(set(base) - {"position", "rotation"})
        if bad:
            raise ValueError(f"base: unknown keys {bad}; allowed: ['position', 'rotation']")
        if base.get("position") is not None:
            cfg["base_position"] = tuple(base["position"])
        if base.get("rotation") is not None:
            cfg["base_rotation"] = tuple(tuple(row) for row in base["rotation"])
        if cfg.get("gravity") is not None:
            cfg["gravity"] = tuple(cfg["gravity"])
        if "displacement_limits" in cfg:
            cfg["displacement_limits"] = _nested_tuple(cfg["displacement_limits"])
        mesh = dict(cfg.pop("mesh", None) or {})
        bad = sorted(set(mesh) - {"circle_vertices", "rings_per_segment"})
        if bad:
            raise ValueError(f"mesh: unknown keys {bad}")
        for key in ("circle_vertices", "rings_per_segment"):
            if key in mesh:
                cfg[f"mesh_{key}"] = mesh[key]
        solver = cfg.pop("solver", None) or {}
        bad = sorted(set(solver) - {"tolerance", "max_iterations", "chunk_size"})
        if bad:
            raise ValueError(f"solver: unknown keys {bad}")
        cfg["solver"] = SolverSettings(**solver)
        return cls(**cfg)

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-serialisable dict in SI units (tendons as ``offset/angle/twist``)."""
        d = asdict(self)
        d["tendons"] = [asdict(t) for t in self.tendons]
        d["base"] = {"position": list(d.pop("base_position")), "rotation": d.pop("base_rotation")}
        d["mesh"] = {
            "circle_vertices": d.pop("mesh_circle_vertices"),
            "rings_per_segment": d.pop("mesh_rings_per_segment"),
        }
        return _lists(d)


def _tendon_from_mapping(i: int, t: Any, length: float) -> Tendon:
    if isinstance(t, Tendon):
        return t
    if not isinstance(t, Mapping):
        raise TypeError(f"tendons[{i}]={t!r}: expected a mapping")
    t = dict(t)
    bad = sorted(set(t) - {"offset", "angle", "angle_deg", "twist", "turns"})
    if bad:
        raise ValueError(f"tendons[{i}]: unknown keys {bad}")
    if "offset" not in t:
        raise ValueError(f"tendons[{i}]: missing 'offset' (m)")
    if "angle" in t and "angle_deg" in t:
        raise ValueError(f"tendons[{i}]: give either 'angle' (rad) or 'angle_deg', not both")
    if "twist" in t and "turns" in t:
        raise ValueError(f"tendons[{i}]: give either 'twist' (rad/m) or 'turns', not both")
    angle = (
        math.radians(_real(f"tendons[{i}].angle_deg", t["angle_deg"]))
        if "angle_deg" in t
        else t.get("angle", 0.0)
    )
    twist = (
        2.0 * math.pi * _real(f"tendons[{i}].turns", t["turns"]) / length
        if "turns" in t
        else t.get("twist", 0.0)
    )
    return Tendon(offset=t["offset"], angle=angle, twist=twist)


def _nested_tuple(x: Any) -> Any:
    if isinstance(x, Sequence) and not isinstance(x, str):
        return tuple(_nested_tuple(y) for y in x)
    return x


def _lists(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _lists(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_lists(y) for y in x]
    return x
