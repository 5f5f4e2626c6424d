"""Is the bound true, and does the robot really collide less?

Two checks of a trajectory:

Monte Carlo
    At every waypoint the mixture is sampled and the share of points that are not in
    free space (the segment from the component mean crosses the mesh, or the point is
    outside a closed cavity) estimates what the bound bounds; :func:`monte_carlo_check`
    reports bound / estimate and flags a waypoint whose bound is below the estimate by
    more than ``sigma`` standard errors.
The simulated robot
    :func:`simulate_rollouts` drives the path-dependent simulated robot along the
    commanded waypoints many times: each rollout starts with a random hysteresis state
    (``tdcr_mdn.sim.hysteresis``), follows the straight segments between waypoints, gets
    trial noise on every arrival, and the Cosserat rod is solved at the effective
    displacements. The robot's body mesh collides when a body vertex is not free or a
    body edge crosses the environment's surface (open3d ray casts,
    :meth:`Environment.is_free` and :meth:`Environment.segments_cross`).

:class:`ValidationSettings` is how a plan runs both checks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tdcr_mdn.planning.bound import (
    collision_bound,
    monte_carlo_collision_probability,
    trajectory_bound,
)
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.sim.hysteresis import HysteresisConfig, TendonHysteresis, straight_path

TRAJECTORIES = ("initial", "bo", "random")  # a plan's trajectories of each task


@dataclass
class ValidationSettings:
    """How a plan validates its trajectories (``validation:`` of ``conf/plan.yaml``;
    registered as the structured config ``schema/validation``).

    Attributes:
        mc_samples: Monte Carlo samples per waypoint.
        mc_sigma: a waypoint is flagged when its bound is below the Monte Carlo estimate
            by more than this many standard errors.
        n_rollouts: simulated-robot rollouts per trajectory (0: no rollouts).
        rollout_trajectories: which trajectories are rolled out.
        path_step: sampling of the commanded segments for the hysteresis, m.
        body_clearance: margin the body mesh keeps from the surface, m.
        seed: seeds the Monte Carlo samples and the rollouts (per task, see
            ``tdcr_mdn.planning.pipeline.run_task``).
    """

    mc_samples: int = 10_000
    mc_sigma: float = 3.0
    n_rollouts: int = 50
    rollout_trajectories: tuple[str, ...] = ("initial", "bo")
    path_step: float = 1e-4
    body_clearance: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        # OmegaConf's to_object passes lists for tuple fields
        self.rollout_trajectories = tuple(str(v) for v in self.rollout_trajectories)
        if int(self.mc_samples) < 1:
            raise ValueError(f"validation.mc_samples={self.mc_samples}: must be >= 1")
        if int(self.n_rollouts) < 0:
            raise ValueError(f"validation.n_rollouts={self.n_rollouts}: must be >= 0")
        unknown = set(self.rollout_trajectories) - set(TRAJECTORIES)
        if unknown:
            raise ValueError(
                f"validation.rollout_trajectories: unknown {sorted(unknown)}; "
                f"allowed {list(TRAJECTORIES)}"
            )
        if not (np.isfinite(self.path_step) and self.path_step > 0):
            raise ValueError(f"validation.path_step={self.path_step}: must be > 0 (metres)")
        if not self.body_clearance >= 0:
            raise ValueError(f"validation.body_clearance={self.body_clearance}: must be >= 0")


@dataclass
class MonteCarloCheck:
    """The bound against Monte Carlo at ``N`` waypoints.

    Attributes:
        bound: ``[N]`` collision bound of each waypoint's mixture.
        estimate: ``[N]`` Monte Carlo estimate of the probability the bound bounds.
        stderr: ``[N]`` its standard error.
        n_samples: samples per waypoint.
        sigma: a waypoint is flagged when ``bound < estimate - sigma * stderr``.
    """

    bound: np.ndarray
    estimate: np.ndarray
    stderr: np.ndarray
    n_samples: int
    sigma: float

    @property
    def violations(self) -> np.ndarray:
        """``[N]`` bool: the bound is below the estimate beyond ``sigma`` standard errors."""
        return self.bound < self.estimate - self.sigma * self.stderr

    @property
    def ratio(self) -> np.ndarray:
        """``[N]`` bound / estimate (NaN where the estimate is 0: no sampled point hit)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.estimate > 0, self.bound / self.estimate, np.nan)

    @property
    def trajectory_estimate(self) -> float:
        """``1 - prod_t (1 - estimate_t)``: the trajectory-level estimate."""
        return float(trajectory_bound(self.estimate))

    def summary(self) -> dict[str, Any]:
        ratio = self.ratio
        hit = np.isfinite(ratio)
        traj_bound = float(trajectory_bound(self.bound))
        traj_mc = self.trajectory_estimate
        return {
            "waypoints": len(self.bound),
            "waypoints_with_hits": int(hit.sum()),
            "ratio_median": float(np.median(ratio[hit])) if hit.any() else None,
            "ratio_min": float(np.min(ratio[hit])) if hit.any() else None,
            "ratio_max": float(np.max(ratio[hit])) if hit.any() else None,
            "violations": int(self.violations.sum()),
            "trajectory_bound": traj_bound,
            "trajectory_estimate": traj_mc,
            "trajectory_ratio": traj_bound / traj_mc if traj_mc > 0 else None,
            "n_samples": self.n_samples,
            "sigma": self.sigma,
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "bound": self.bound.tolist(),
            "estimate": self.estimate.tolist(),
            "stderr": self.stderr.tolist(),
            "flagged": self.violations.tolist(),
            **self.summary(),
        }


def monte_carlo_check(
    gmm: Any,
    env: Environment,
    *,
    n_samples: int = 10_000,
    sigma: float = 3.0,
    seed: int | None = 0,
    bound: Any = None,
) -> MonteCarloCheck:
    """Compare :func:`collision_bound` with Monte Carlo at each of the mixture's ``B`` waypoints.

    Args:
        gmm: mixtures of batch ``B`` (one per waypoint), robot-base frame, metres.
        env: the environment.
        n_samples: Monte Carlo samples per waypoint.
        sigma: standard errors by which the bound may fall below the estimate unflagged.
        seed: seeds the samples.
        bound: ``[B]`` the bounds if already computed.
    """
    if not sigma >= 0:
        raise ValueError(f"validation.mc_sigma={sigma}: must be >= 0")
    estimate, stderr = monte_carlo_collision_probability(gmm, env, int(n_samples), seed=seed)
    p = collision_bound(gmm, env) if bound is None else np.asarray(bound, dtype=np.float64)
    if p.shape != estimate.shape:
        raise ValueError(f"bound: expected shape {estimate.shape}, got {p.shape}")
    return MonteCarloCheck(p, estimate, stderr, int(n_samples), float(sigma))


def body_edges(faces: Any) -> np.ndarray:
    """Unique undirected edges ``[E, 2]`` of a triangle mesh's faces ``[F, 3]``."""
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or f.size == 0:
        raise ValueError(f"faces: expected shape [F, 3] with F > 0, got {f.shape}")
    edges = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(edges, axis=0)


def body_collisions(
    env: Environment, vertices: Any, edges: np.ndarray, clearance: float = 0.0
) -> np.ndarray:
    """Whether each body mesh collides with the environment.

    Args:
        env: the environment.
        vertices: ``[B, V, 3]`` m, body vertices of ``B`` shapes (same topology).
        edges: ``[E, 2]`` vertex indices of the body's edges (:func:`body_edges`).
        clearance: a vertex closer than this to the surface collides, m.

    Returns:
        ``[B]`` bool: a vertex not free (outside a cavity, or within ``clearance`` of
        the surface) or an edge crossing the surface. Shapes with NaN vertices (an
        unconverged solve) are reported as not colliding; callers count them apart.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 3:
        raise ValueError(f"vertices: expected shape [B, V, 3], got {v.shape}")
    b, n_v, _ = v.shape
    finite = np.isfinite(v).all(axis=(1, 2))
    out = np.zeros(b, dtype=bool)
    if not finite.any():
        return out
    vf = v[finite]
    flat = vf.reshape(-1, 3)
    if clearance > 0:
        free = env.is_free(flat, clearance)
    elif env.is_closed:
        # A vertex exactly on the surface ends an edge that touches it (caught below),
        # so without a margin only "inside" needs asking, not the (slower) distance.
        free = env.inside(flat)
    else:
        free = np.ones(len(flat), dtype=bool)
    free = free.reshape(len(vf), n_v).all(axis=1)
    starts = vf[:, edges[:, 0]].reshape(-1, 3)
    ends = vf[:, edges[:, 1]].reshape(-1, 3)
    crossed = env.segments_cross(starts, ends).reshape(len(vf), len(edges)).any(axis=1)
    out[finite] = ~free | crossed
    return out


@dataclass
class RolloutResult:
    """The simulated robot driven ``R`` times along ``N`` commanded waypoints.

    Attributes:
        collided: ``[R, N]`` bool, the body mesh collides at the waypoint.
        converged: ``[R, N]`` bool, the rod solver converged (else no shape: not counted).
        effective: ``[R, N, T]`` m, effective displacements on arrival.
        tip_positions: ``[R, N, 3]`` m, base frame (NaN where not converged).
    """

    collided: np.ndarray
    converged: np.ndarray
    effective: np.ndarray
    tip_positions: np.ndarray

    @property
    def n_rollouts(self) -> int:
        return int(self.collided.shape[0])

    @property
    def collision_rate(self) -> float:
        """Share of rollouts that collide at one waypoint or more."""
        return float(self.collided.any(axis=1).mean())

    @property
    def waypoint_rates(self) -> np.ndarray:
        """``[N]`` share of rollouts colliding at each waypoint."""
        return self.collided.mean(axis=0)

    @property
    def interior_collision_rate(self) -> float:
        """Share of rollouts that collide between the endpoints (what optimisation can change)."""
        return (
            float(self.collided[:, 1:-1].any(axis=1).mean()) if self.collided.shape[1] > 2 else 0.0
        )

    def summary(self) -> dict[str, Any]:
        return {
            "n_rollouts": self.n_rollouts,
            "collision_rate": self.collision_rate,
            "interior_collision_rate": self.interior_collision_rate,
            "endpoint_collision_rate": float(self.collided[:, [0, -1]].any(axis=1).mean()),
            "waypoint_rate_max": float(self.waypoint_rates.max()),
            "unconverged": int((~self.converged).sum()),
        }

    def to_dict(self) -> dict[str, Any]:
        return {**self.summary(), "waypoint_rates": self.waypoint_rates.tolist()}


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


def simulate_rollouts(
    robot: Any,
    hysteresis: HysteresisConfig,
    env: Environment,
    waypoints: Any,
    *,
    n_rollouts: int,
    rng: np.random.Generator,
    path_step: float = 1e-4,
    clearance: float = 0.0,
) -> RolloutResult:
    """Roll the path-dependent simulated robot along a commanded trajectory.

    Args:
        robot: a :class:`tdcr_mdn.robot.TendonRobot` (``solve_displacements``,
            ``body_vertices``, ``body_faces``).
        hysteresis: the tendon hysteresis (``conf/uncertainty/*.yaml``); its initial
            state rule (``random``: the start's history is unknown) and trial noise
            apply per rollout.
        env: the environment (robot-base frame).
        waypoints: ``[N, T]`` m, commanded displacements, visited in order along
            straight segments.
        n_rollouts: ``R``, independent rollouts.
        rng: draws the initial hysteresis states and the trial noise.
        path_step: sampling of the commanded segments for the play operators, m.
        clearance: margin a body vertex keeps from the surface, m.

    Returns:
        :class:`RolloutResult`. The rod is solved waypoint by waypoint for all rollouts
        at once, warm-started from the previous waypoint's shapes.
    """
    path = np.asarray(waypoints, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != robot.n_tendons or len(path) < 1:
        raise ValueError(
            f"waypoints: expected shape [N >= 1, {robot.n_tendons}] m, got {path.shape}"
        )
    r = int(n_rollouts)
    if r < 1:
        raise ValueError(f"validation.n_rollouts={n_rollouts}: must be >= 1")
    edges = body_edges(robot.body_faces())
    n, t = path.shape
    hyst = TendonHysteresis(hysteresis, t)
    hyst.reset(np.repeat(path[:1], r, axis=0), rng)
    collided = np.zeros((r, n), dtype=bool)
    converged = np.zeros((r, n), dtype=bool)
    effective = np.empty((r, n, t))
    tips = np.full((r, n, 3), np.nan)
    init = None
    for k in range(n):
        target = np.repeat(path[k : k + 1], r, axis=0)
        if k > 0:
            previous = np.repeat(path[k - 1 : k], r, axis=0)
            hyst.drive(straight_path(previous, target, path_step))
        effective[:, k] = hyst.effective(target, rng)
        # The play can take an effective displacement just past the commanded box.
        sol = robot.solve_displacements(effective[:, k], init=init, check_limits=False)
        ok = _numpy(sol.converged).astype(bool)
        converged[:, k] = ok
        collided[:, k] = body_collisions(env, robot.body_vertices(sol), edges, clearance) & ok
        tips[:, k] = _numpy(sol.positions)[:, -1]
        init = sol if ok.all() else None
    return RolloutResult(collided, converged, effective, tips)
