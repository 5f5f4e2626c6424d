"""The tendon-driven continuum robot: parameters, validated inputs, solved shapes."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import torch
import trimesh

from tdcr_mdn.robot.config import Disks, RobotConfig, SolverSettings, robot_config
from tdcr_mdn.robot.constant_curvature import ConstantCurvatureSolution, solve_constant_curvature
from tdcr_mdn.robot.geometry import BodyMesh
from tdcr_mdn.robot.kernels import solve_chunk_compiled
from tdcr_mdn.robot.routing import Tendon
from tdcr_mdn.robot.statics import CosseratRod, StrainState, solve_chunk

_DTYPE = torch.float64
# Gauss points per chunk when SolverSettings.chunk_size is 0: small enough for the
# per-node temporaries to stay in the CPU cache, large enough to amortise torch's overhead.
_AUTO_CHUNK_NODES = 6144


@dataclass
class RodSolution:
    """Solved shapes of a batch of ``B`` configurations.

    Attributes:
        positions: ``[B, S, 3]`` m, backbone from base (s = 0) to tip (s = L), base frame.
        rotations: ``[B, S, 3, 3]`` body frames (columns = body axes), base frame.
        arc_length: ``[S]`` m, reference arc length of the nodes.
        tensions: ``[B, T]`` N, never negative; exactly 0 for a slack tendon.
        converged: ``[B]`` bool. Where False, ``positions`` and ``rotations`` are NaN (an
            unconverged shape is never handed out as valid); ``tensions``, ``strains`` and
            ``residual`` hold the last iterate, for diagnosis or as a warm start.
        residual: ``[B]`` dimensionless residual of the returned state (local equilibrium in
            strain units, tendon-length and complementarity errors over the length).
        within_limits: ``[B]`` bool, every tension <= the robot's ``tension_limit`` (the
            shape is physically solved either way; data collection drops these).
        tendon_lengths: ``[B, T]`` m, tendon path lengths along the solved backbone.
        displacements: ``[B, T]`` m, rest length minus path length: the displacement at
            which each tendon is just taut in this shape (equals the command for taut
            tendons, is larger for slack ones).
        strains: ``[B, G, 6]`` body twists ``(v, u)`` at the solver's Gauss points.
        strain_arc_length: ``[G]`` m, arc lengths of the Gauss points.
    """

    positions: torch.Tensor
    rotations: torch.Tensor
    arc_length: torch.Tensor
    tensions: torch.Tensor
    converged: torch.Tensor
    residual: torch.Tensor
    within_limits: torch.Tensor
    tendon_lengths: torch.Tensor
    displacements: torch.Tensor
    strains: torch.Tensor
    strain_arc_length: torch.Tensor

    @property
    def batch_size(self) -> int:
        return int(self.positions.shape[0])

    def __len__(self) -> int:
        return self.batch_size

    def __getitem__(self, index: Any) -> RodSolution:
        """Sub-batch (``index``: int, slice, index or boolean tensor/array)."""
        if isinstance(index, int):
            index = slice(index, index + 1) if index != -1 else slice(-1, None)
        if isinstance(index, np.ndarray):
            index = torch.from_numpy(index)
        shared = {"arc_length", "strain_arc_length"}
        return RodSolution(
            **{
                f.name: getattr(self, f.name) if f.name in shared else getattr(self, f.name)[index]
                for f in fields(self)
            }
        )

    @property
    def tip_positions(self) -> torch.Tensor:
        """``[B, 3]`` m."""
        return self.positions[:, -1]


def _snap(ends: np.ndarray, breaks: np.ndarray, length: float) -> np.ndarray:
    """``ends`` moved onto the ``breaks`` they are within ``1e-9 length`` of (a tendon
    ending at a disk ends on the disk's node, not a rounding error away from it)."""
    out = ends.copy()
    for i, e in enumerate(ends):
        near = np.abs(breaks - e) <= 1e-9 * length
        if near.any():
            out[i] = breaks[np.argmax(near)]
    return out


def _node_grid(
    length: float, n_nodes: int, disk_s: np.ndarray, tendon_ends: np.ndarray
) -> np.ndarray:
    """``[S]`` node arc lengths (m) with every disk centre and every tendon end on a node.

    The ``S - 1`` solver segments are shared out over the intervals between disks and
    tendon ends in proportion to their lengths (at least one each), so no termination lies
    inside a solver segment; evenly spaced disks and ``S - 1`` a multiple of the disk count
    give a uniform grid.
    """
    breaks = np.unique(np.concatenate(([0.0], disk_s, [length])))
    breaks = np.unique(np.concatenate((breaks, _snap(tendon_ends, breaks, length))))
    spans = np.diff(breaks)
    n_seg = n_nodes - 1
    if n_seg < spans.size:
        raise ValueError(
            f"n_nodes={n_nodes!r}: need at least {spans.size + 1} nodes to put a node at "
            f"each of the {disk_s.size} disks and every tendon end"
        )
    ideal = spans / length * n_seg
    counts = np.maximum(1, np.floor(ideal).astype(int))
    while counts.sum() < n_seg:
        counts[np.argmax(ideal - counts)] += 1
    while counts.sum() > n_seg:
        counts[np.argmax(np.where(counts > 1, counts - ideal, -np.inf))] -= 1
    nodes = [breaks[0]]
    for a, b, c in zip(breaks[:-1], breaks[1:], counts, strict=True):
        nodes.extend(np.linspace(a, b, c + 1)[1:])
    nodes = np.asarray(nodes)
    nodes[-1] = length
    return nodes


class TendonRobot:
    """A tendon-driven continuum robot with a Cosserat-rod backbone.

    Construct directly with keyword arguments (the fields of :class:`RobotConfig`, SI
    units) or from a config mapping with :meth:`from_config`::

        robot = TendonRobot(length=0.2, backbone_radius=0.003, youngs_modulus=91e6,
                            poisson_ratio=0.3, tendons=[Tendon(offset=0.008), ...],
                            gravity=(0.0, 0.0, -9.81))

    Gravity None or zero means no distributed load. Shapes are expressed in the base frame
    (backbone leaving the origin along +z); gravity is given in the world frame and turned
    into the base frame with ``base_rotation``.
    """

    def __init__(self, **kwargs: Any) -> None:
        if "tendons" in kwargs:
            kwargs["tendons"] = tuple(kwargs["tendons"])
        try:
            self.config = RobotConfig(**kwargs)
        except TypeError as exc:
            if "unexpected keyword" in str(exc) or "missing" in str(exc):
                allowed = [f.name for f in fields(RobotConfig)]
                raise TypeError(f"TendonRobot: {exc}; allowed keywords: {allowed}") from None
            raise
        cfg = self.config
        self.tendons: list[Tendon] = list(cfg.tendons)
        self.n_tendons = len(self.tendons)
        self.length = cfg.length
        self.backbone_radius = cfg.backbone_radius
        self.youngs_modulus = cfg.youngs_modulus
        self.poisson_ratio = cfg.poisson_ratio
        self.shear_modulus = cfg.youngs_modulus / (2.0 * (1.0 + cfg.poisson_ratio))
        self.tension_limit = cfg.tension_limit
        self.disks = cfg.disks if cfg.disks is not None else Disks(count=0)
        self.solver: SolverSettings = cfg.solver
        area = math.pi * cfg.backbone_radius**2
        inertia = math.pi * cfg.backbone_radius**4 / 4.0
        E, G = cfg.youngs_modulus, self.shear_modulus
        # K_se = diag(GA, GA, EA), K_bt = diag(EI, EI, GJ) with J = 2 I (circular section).
        self.stiffness = (G * area, G * area, E * area, E * inertia, E * inertia, 2.0 * G * inertia)
        self.base_position = torch.tensor(cfg.base_position, dtype=_DTYPE)
        self.base_rotation = torch.tensor(cfg.base_rotation, dtype=_DTYPE)
        g_world = [0.0, 0.0, 0.0] if cfg.gravity is None else cfg.gravity
        self.gravity = torch.tensor(g_world, dtype=_DTYPE)
        self.gravity_base = self.base_rotation.T @ self.gravity
        lim = torch.tensor(cfg.displacement_limits, dtype=_DTYPE)
        self.displacement_limits = (lim[:, 0].clone(), lim[:, 1].clone())
        # data sets store displacements in float32, whose rounding can put a configuration
        # at a limit just outside it: within one float32 spacing of a limit counts as on it
        self._limit_slack = tuple(_float32_spacing(x) for x in self.displacement_limits)
        n_d = self.disks.count
        if self.disks.arc_lengths is not None:
            disk_s = np.asarray(self.disks.arc_lengths, dtype=float)
        else:
            disk_s = cfg.length * np.arange(1, n_d + 1) / max(n_d, 1)
        ends = np.array([t.end_on(cfg.length) for t in self.tendons])
        nodes = _node_grid(cfg.length, cfg.n_nodes, disk_s, ends)
        # a tendon ending within rounding of a node ends on it (at the tip: end None)
        self.tendons = [
            t if t.end is None else replace(t, end=None if e == cfg.length else float(e))
            for t, e in zip(self.tendons, _snap(ends, nodes, cfg.length), strict=True)
        ]
        ends = [t.end_on(cfg.length) for t in self.tendons]
        self.tendon_ends = torch.tensor(ends, dtype=_DTYPE)  # [T] m, each on a node
        self.segment_ends = torch.unique(self.tendon_ends)  # [M] m, increasing
        self.arc_length = torch.from_numpy(nodes).to(_DTYPE)
        self.disk_node_indices = torch.from_numpy(
            np.searchsorted(nodes, disk_s - 1e-12 * cfg.length).astype(np.int64)
        )
        self.disk_arc_lengths = torch.from_numpy(disk_s).to(_DTYPE)
        self.disk_radius = self.disks.radius
        self.disk_thickness = self.disks.thickness
        self.rod = CosseratRod(
            cfg.length,
            self.stiffness,
            self.tendons,
            self.arc_length,
            distributed_mass=cfg.density * area,
            point_masses=tuple((int(i), self.disks.mass) for i in self.disk_node_indices),
            gravity=self.gravity_base,
        )
        self.rest_lengths = self.rod.rest_lengths.clone()
        self.mesh = BodyMesh(
            self.rod.n_nodes,
            cfg.backbone_radius,
            self.disk_node_indices.numpy(),
            self.disks.radius,
            self.disks.thickness,
            circle_vertices=cfg.mesh_circle_vertices,
            rings_per_segment=cfg.mesh_rings_per_segment,
        )

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> TendonRobot:
        """Robot from ``conf/robot/*.yaml`` (a DictConfig or plain mapping)."""
        return cls.from_robot_config(robot_config(cfg))

    @classmethod
    def from_robot_config(cls, config: RobotConfig) -> TendonRobot:
        return cls(**{f.name: getattr(config, f.name) for f in fields(RobotConfig)})

    def __repr__(self) -> str:
        return (
            f"TendonRobot(length={self.length}, n_tendons={self.n_tendons}, "
            f"n_nodes={self.rod.n_nodes}, disks={self.disks.count}, "
            f"gravity={tuple(self.gravity.tolist())})"
        )

    @property
    def n_nodes(self) -> int:
        return self.rod.n_nodes

    @property
    def has_load(self) -> bool:
        """True when the robot's own weight is a load (gravity on and a mass)."""
        return self.rod.has_gravity

    # ------------------------------------------------------------ validation
    def _batch(self, x: Any, name: str, width: int, unit: str) -> torch.Tensor:
        if isinstance(x, np.ndarray):
            x = torch.from_numpy(x)
        elif not isinstance(x, torch.Tensor):
            try:
                x = torch.as_tensor(np.asarray(x, dtype=np.float64))
            except (TypeError, ValueError):
                raise TypeError(f"{name}: expected a [B, {width}] array of {unit}") from None
        if x.is_complex() or x.dtype == torch.bool:
            raise TypeError(f"{name}: expected real numbers, got dtype {x.dtype}")
        if x.dim() != 2 or x.shape[1] != width:
            raise ValueError(f"{name}: expected shape [B, {width}], got {tuple(x.shape)}")
        if x.shape[0] == 0:
            raise ValueError(f"{name}: empty batch (shape {tuple(x.shape)})")
        x = x.to(_DTYPE)
        bad = ~torch.isfinite(x)
        if bool(bad.any()):
            b, j = (int(v) for v in bad.nonzero()[0])
            raise ValueError(f"{name}[{b}, {j}]={x[b, j].item()!r}: must be finite")
        return x

    def _check_tensions(self, tau: Any, check_limits: bool) -> torch.Tensor:
        tau = self._batch(tau, "tensions", self.n_tendons, "N")
        low = tau < 0.0
        if bool(low.any()):
            b, j = (int(v) for v in low.nonzero()[0])
            raise ValueError(
                f"tensions[{b}, {j}]={tau[b, j].item()!r} N: tendons cannot push; allowed "
                f"range is [0, {self.tension_limit!r}] N"
            )
        high = tau > self.tension_limit
        if check_limits and bool(high.any()):
            b, j = (int(v) for v in high.nonzero()[0])
            raise ValueError(
                f"tensions[{b}, {j}]={tau[b, j].item()!r} N: outside the allowed range "
                f"[0, {self.tension_limit!r}] N (tension_limit)"
            )
        return tau

    def _check_displacements(self, d: Any, check_limits: bool) -> torch.Tensor:
        d = self._batch(d, "displacements", self.n_tendons, "m")
        lo, hi = self.displacement_limits
        slack_lo, slack_hi = self._limit_slack
        out = (d < lo - slack_lo) | (d > hi + slack_hi)
        if check_limits and bool(out.any()):
            b, j = (int(v) for v in out.nonzero()[0])
            raise ValueError(
                f"displacements[{b}, {j}]={d[b, j].item()!r} m: outside the allowed range "
                f"[{lo[j].item()!r}, {hi[j].item()!r}] m of tendon {j}"
            )
        if check_limits:
            d = torch.minimum(torch.maximum(d, lo), hi)
        # Physical bound regardless of limits: a tendon cannot be pulled by its rest length.
        too_far = d >= self.rest_lengths
        if bool(too_far.any()):
            b, j = (int(v) for v in too_far.nonzero()[0])
            raise ValueError(
                f"displacements[{b}, {j}]={d[b, j].item()!r} m: must be below the tendon's "
                f"rest length {self.rest_lengths[j].item()!r} m"
            )
        return d

    def _check_tip_force(self, f: Any, batch: int) -> torch.Tensor | None:
        if f is None:
            return None
        f = self._batch(f, "tip_force", 3, "N")
        if f.shape[0] != batch:
            raise ValueError(f"tip_force: batch {f.shape[0]} does not match the {batch} configs")
        return f

    def _check_init(self, init: RodSolution | None, batch: int) -> RodSolution | None:
        if init is None:
            return None
        if not isinstance(init, RodSolution):
            raise TypeError(f"init: expected a RodSolution or None, got {type(init).__name__}")
        if init.strains.shape != (batch, self.rod.n_gauss, 6):
            raise ValueError(
                f"init: strains of shape {tuple(init.strains.shape)} do not match "
                f"[{batch}, {self.rod.n_gauss}, 6] (same robot and batch size required)"
            )
        return init

    # ------------------------------------------------------------- solving
    def _chunks(self, batch: int) -> list[slice]:
        if self.solver.backend == "compiled":
            return [slice(0, batch)]  # every configuration is its own solve
        size = self.solver.chunk_size or max(1, _AUTO_CHUNK_NODES // self.rod.n_gauss)
        return [slice(i, min(i + size, batch)) for i in range(0, batch, size)]

    def _solve_chunk(self, *args: Any) -> tuple[StrainState, torch.Tensor, torch.Tensor]:
        """One chunk through the configured backend (``solver.backend``)."""
        if self.solver.backend == "compiled":
            return solve_chunk_compiled(self.rod, *args)
        return solve_chunk(self.rod, *args)

    def solve_tensions(
        self,
        tensions: Any,
        tip_force: Any = None,
        init: RodSolution | None = None,
        check_limits: bool = True,
    ) -> RodSolution:
        """Shape for given tendon tensions (gravity as configured).

        Args:
            tensions: ``[B, T]`` N, in ``[0, tension_limit]``.
            tip_force: optional ``[B, 3]`` N, dead force at the tip, base frame.
            init: warm start (a solution of the same robot and batch size).
            check_limits: reject tensions above ``tension_limit`` (default True).

        Returns:
            A :class:`RodSolution`.
        """
        tau = self._check_tensions(tensions, check_limits)
        B = tau.shape[0]
        f = self._check_tip_force(tip_force, B)
        init = self._check_init(init, B)
        tol, iters = self.solver.tolerance, self.solver.max_iterations
        parts = []
        for sl in self._chunks(B):
            xi0 = None if init is None else init.strains[sl].to(_DTYPE)
            ff = None if f is None else f[sl]
            parts.append(self._solve_chunk("tension", tau[sl], ff, xi0, None, tol, iters))
        return self._assemble(parts)

    def solve_displacements(
        self,
        displacements: Any,
        init: RodSolution | None = None,
        tip_force: Any = None,
        check_limits: bool = True,
    ) -> RodSolution:
        """Shape and tensions for given tendon displacements (gravity as configured).

        Tendon ``i`` is an inextensible string of length ``rest_length_i - d_i`` from the
        actuator to its end (the tip or its termination): taut tendons follow the backbone
        with exactly that length, a tendon whose path is shorter is slack with tension
        exactly 0.

        Args:
            displacements: ``[B, T]`` m, positive = pulled, within ``displacement_limits``.
            init: warm start (a solution of the same robot and batch size).
            tip_force: optional ``[B, 3]`` N, dead force at the tip, base frame.
            check_limits: reject displacements outside ``displacement_limits``.

        Returns:
            A :class:`RodSolution`; check ``converged`` and ``within_limits``.
        """
        d = self._check_displacements(displacements, check_limits)
        B = d.shape[0]
        f = self._check_tip_force(tip_force, B)
        init = self._check_init(init, B)
        free = self.rest_lengths - d
        tol, iters = self.solver.tolerance, self.solver.max_iterations
        parts = []
        for sl in self._chunks(B):
            xi0 = tau0 = None
            if init is not None:
                xi0, tau0 = init.strains[sl].to(_DTYPE), init.tensions[sl].to(_DTYPE)
            ff = None if f is None else f[sl]
            parts.append(self._solve_chunk("displacement", free[sl], ff, xi0, tau0, tol, iters))
        return self._assemble(parts)

    def _assemble(self, parts: list[tuple[StrainState, torch.Tensor, torch.Tensor]]) -> RodSolution:
        xi = torch.cat([s.xi for s, _, _ in parts])
        tau = torch.cat([s.tau for s, _, _ in parts]).clamp_min(0.0)
        res = torch.cat([s.residual for s, _, _ in parts])
        R = torch.cat([r for _, r, _ in parts])
        p = torch.cat([q for _, _, q in parts])
        ell = torch.cat([s.lengths for s, _, _ in parts])
        converged = torch.isfinite(res) & (res < self.solver.tolerance)
        bad = ~converged
        if bool(bad.any()):
            p = p.clone()
            R = R.clone()
            p[bad] = math.nan
            R[bad] = math.nan
        return RodSolution(
            positions=p,
            rotations=R,
            arc_length=self.arc_length,
            tensions=tau,
            converged=converged,
            residual=res,
            within_limits=(tau <= self.tension_limit).all(-1),
            tendon_lengths=ell,
            displacements=self.rest_lengths - ell,
            strains=xi,
            strain_arc_length=self.rod.gauss,
        )

    def tendon_displacements(self, solution: RodSolution) -> torch.Tensor:
        """``[B, T]`` m: displacements that make every tendon just taut in ``solution``."""
        return solution.displacements

    # --------------------------------------------------------- derivatives
    def tip_jacobian(self, tensions: Any, tip_force: Any = None) -> torch.Tensor:
        """``[B, 3, T]`` m/N: derivative of the tip position with respect to the tensions.

        Implicit differentiation of the discrete equilibrium (loads as configured): with
        ``Phi(xi, tau) = 0`` the local equations at every Gauss point, loads computed from
        the shape, ``d xi / d tau = -(dPhi/dxi)^-1 dPhi/dtau``; the partial derivatives and
        the tip's dependence on the strains come from autograd. Meant for small batches.
        """
        tau = self._check_tensions(tensions, check_limits=False)
        f = self._check_tip_force(tip_force, tau.shape[0])
        sol = self.solve_tensions(tau, tip_force=f, check_limits=False)
        if not bool(sol.converged.all()):
            bad = int((~sol.converged).nonzero()[0])
            raise RuntimeError(f"tip_jacobian: configuration {bad} did not converge")
        rod = self.rod
        G = rod.n_gauss
        out = torch.empty(tau.shape[0], 3, self.n_tendons, dtype=_DTYPE)
        loaded = rod.has_gravity or f is not None
        for b in range(tau.shape[0]):
            fb = None if f is None else f[b : b + 1]

            def residual(x: torch.Tensor, t: torch.Tensor, fb=fb) -> torch.Tensor:
                X = x.reshape(1, G, 6).permute(2, 0, 1)
                target = None
                if loaded:
                    R, p, Rg, pg = rod.kinematics(x.reshape(1, G, 6), with_gauss=True)
                    target = rod.load_targets(R, p, Rg, pg, fb)
                F, _, _ = rod.local_residual(X, t.reshape(1, 1, -1), target)
                return F.permute(1, 2, 0).reshape(-1)

            def tip(x: torch.Tensor) -> torch.Tensor:
                return rod.kinematics(x.reshape(1, G, 6))[1][0, -1]

            x0 = sol.strains[b].reshape(-1).clone()
            d_x, d_t = torch.autograd.functional.jacobian(residual, (x0, tau[b].clone()))
            d_xi = -torch.linalg.solve(d_x, d_t)  # [6G, T]
            d_tip = torch.autograd.functional.jacobian(tip, x0)  # [3, 6G]
            out[b] = d_tip @ d_xi
        return out

    # ---------------------------------------------------- constant curvature
    def constant_curvature_solution(self, displacements: Any) -> ConstantCurvatureSolution:
        """The classical constant-curvature arcs (see :mod:`.constant_curvature`): one arc
        per segment (piecewise constant curvature) when tendons end before the tip."""
        d = self._check_displacements(displacements, check_limits=True)
        E = self.youngs_modulus
        area = math.pi * self.backbone_radius**2
        inertia = math.pi * self.backbone_radius**4 / 4.0
        return solve_constant_curvature(
            d,
            self.tendons,
            self.length,
            E * area,
            E * inertia,
            self.arc_length,
        )

    def constant_curvature(self, displacements: Any) -> torch.Tensor:
        """``[B, S, 3]`` m: constant-curvature baseline shapes for displacements ``[B, T]``."""
        return self.constant_curvature_solution(displacements).positions

    # --------------------------------------------------------------- geometry
    def disk_poses(self, solution: RodSolution) -> tuple[torch.Tensor, torch.Tensor]:
        """Disk centres ``[B, n_disks, 3]`` m and frames ``[B, n_disks, 3, 3]``, base frame."""
        idx = self.disk_node_indices
        return solution.positions[:, idx], solution.rotations[:, idx]

    def body_faces(self) -> np.ndarray:
        """``[F, 3]`` int64 triangles of the body mesh (same for every shape)."""
        return self.mesh.faces

    def body_vertices(self, solution: RodSolution) -> np.ndarray:
        """``[B, V, 3]`` m float64 body-mesh vertices, base frame (NaN where unconverged)."""
        return self.mesh.vertices(
            solution.positions, solution.rotations, solution.strains, solution.arc_length
        )

    def body_mesh(self, solution: RodSolution, index: int = 0) -> trimesh.Trimesh:
        """``trimesh.Trimesh`` of configuration ``index`` (tube and disks, base frame)."""
        if not -solution.batch_size <= index < solution.batch_size:
            raise IndexError(f"index={index!r}: solution holds {solution.batch_size} shapes")
        vertices = self.body_vertices(solution[index])[0]
        return trimesh.Trimesh(vertices=vertices, faces=self.mesh.faces, process=False)


def _float32_spacing(x: torch.Tensor) -> torch.Tensor:
    """The float32 spacing at each of ``x`` (float64): how far float32 storage moves it."""
    values = np.abs(x.detach().cpu().numpy()).astype(np.float32)
    return torch.from_numpy(np.spacing(values).astype(np.float64)).to(x.dtype)
