"""The simulated robot's collision rate along a whole commanded motion.

``P_robot(path)`` is the probability that some point of the robot's body comes within the
clearance ``delta`` of the environment at some instant of a commanded motion: the waypoints
``path [W, T]`` (m, tendon displacements) visited in order along straight segments, the
motion between them included. :func:`simulated_collision_rate` estimates it with the
path-dependent simulated robot (``tdcr_mdn.sim.hysteresis``), ``R`` rollouts at a time:

1. *Start.* As in the data protocol (``tdcr_mdn.sim.protocol``), each rollout starts at a
   random configuration with the hysteresis config's initial play state (``random``: the
   start's history is unknown). The protocol draws starts from the feasible points of a
   grid over the displacement box; without a grid, a start is drawn uniformly from the box
   and drawn again while its nominal solve does not converge or needs more than the
   tension limit (the protocol's feasibility rule).
2. *Approach.* A straight commanded move from the start to ``path[0]`` drives the play
   operators; it is not checked (the robot was somewhere before the motion).
3. *Motion.* The commanded motion is checked at the states of :func:`densify_path` (the
   waypoints plus enough states on every segment that the nominal body moves at most
   ``max_body_step`` between consecutive ones). Between checked states the play operators
   are driven at ``path_step`` resolution; at each checked state the rod is solved at the
   effective displacements (all rollouts in one batch, warm-started from the previous
   state) and the body mesh is collided with the environment as in
   :func:`tdcr_mdn.planning.validation.body_collisions` (a vertex not free or within the
   clearance, or an edge crossing the surface).

Trial noise: one Gaussian draw per rollout on every arrival at a waypoint (as the protocol
and :func:`~tdcr_mdn.planning.validation.simulate_rollouts` do); at a checked state on a
segment the noise is blended linearly from the previous arrival's draw to the next one's,
so the effective displacement moves continuously and its distribution does not depend on
how densely the segment is checked.

A rollout collides when any checked state collides. A rollout with an unconverged rod
solve at any checked state is counted apart (``n_unconverged``), never as collision-free;
the rate is colliding / converged rollouts with a Clopper-Pearson interval
(:class:`tdcr_mdn.planning.stats.RateEstimate`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from tdcr_mdn.config import build
from tdcr_mdn.planning.collider import BodyCollider, PartMemory
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.stats import RateEstimate
from tdcr_mdn.robot import RodSolution, TendonRobot
from tdcr_mdn.sim.hysteresis import HysteresisConfig, TendonHysteresis, straight_path

log = logging.getLogger(__name__)

_REFINE_ROUNDS = 8  # densify_path: refinement rounds before the spacing is declared unreachable
_START_ROUNDS = 20  # redraws of starts whose nominal solve is infeasible


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


# ------------------------------------------------------------------------- dense motion
@dataclass
class DenseMotion:
    """A commanded path with the states checked along it.

    Attributes:
        states: ``[W', T]`` m, commanded displacements in order (the waypoints included).
        segment: ``[W']`` int, the segment of each state: 0 for ``path[0]``, ``k`` for a
            state on the move from ``path[k - 1]`` to ``path[k]``.
        fraction: ``[W']`` in (0, 1], how far along its segment (1 at ``path[k]``; 1 for
            ``path[0]``).
        vertices: ``[W', V, 3]`` m, the nominal body at each state (NaN where the nominal
            solve did not converge).
        nominal: the nominal solution at every state (batch ``W'``).
        within_limits: ``[W']`` bool, the nominal solve stays within the tension limit.
    """

    states: np.ndarray
    segment: np.ndarray
    fraction: np.ndarray
    vertices: np.ndarray
    nominal: RodSolution
    within_limits: np.ndarray

    @property
    def start(self) -> RodSolution:
        """The nominal solution at ``path[0]`` (batch 1), a warm start for rollouts."""
        return self.nominal[0]

    def __getitem__(self, index: slice) -> DenseMotion:
        """The states ``index`` (a slice) with their nominal shapes, segments unchanged."""
        if not isinstance(index, slice):
            raise TypeError(f"DenseMotion[{index!r}]: only slices select states")
        return DenseMotion(
            self.states[index],
            self.segment[index],
            self.fraction[index],
            self.vertices[index],
            self.nominal[index],
            self.within_limits[index],
        )

    @property
    def waypoints(self) -> np.ndarray:
        """``[W]`` indices of the original waypoints in ``states``."""
        return np.flatnonzero(self.fraction == 1.0)


def _check_path(robot: TendonRobot, path: Any) -> np.ndarray:
    p = np.asarray(path, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != robot.n_tendons or len(p) < 1:
        raise ValueError(f"path: expected shape [W >= 1, {robot.n_tendons}] m, got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("path: contains NaN or infinite displacements")
    lo, hi = (_numpy(v).astype(np.float64) for v in robot.displacement_limits)
    out = (p < lo - 1e-12) | (p > hi + 1e-12)
    if out.any():
        w, j = (int(v) for v in np.argwhere(out)[0])
        raise ValueError(
            f"path[{w}, {j}]={p[w, j]!r} m: outside tendon {j}'s displacement limits "
            f"[{lo[j]!r}, {hi[j]!r}] m"
        )
    return p


def _cat(parts: list[RodSolution]) -> RodSolution:
    """One solution of the shapes of ``parts``, in order."""
    shared = ("arc_length", "strain_arc_length")
    return RodSolution(
        **{
            f.name: getattr(parts[0], f.name)
            if f.name in shared
            else torch.cat([getattr(q, f.name) for q in parts])
            for f in dataclasses.fields(RodSolution)
        }
    )


def _steps(vertices: np.ndarray) -> np.ndarray:
    """``[N - 1]`` m, the largest vertex displacement between consecutive bodies ``[N, V, 3]``
    (NaN where one of the two is unconverged)."""
    return np.linalg.norm(np.diff(vertices, axis=0), axis=-1).max(axis=-1)


def _at(p: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Commanded states ``[N, T]`` at path positions ``u`` (``k + f``: a fraction ``f`` of
    the way from ``path[k]`` to ``path[k + 1]``); the waypoints exactly at whole ``u``."""
    k = np.clip(np.floor(u).astype(np.int64), 0, max(len(p) - 2, 0))
    out = p[k] + (u - k)[:, None] * (p[np.minimum(k + 1, len(p) - 1)] - p[k])
    whole = u == np.round(u)
    out[whole] = p[np.round(u[whole]).astype(np.int64)]
    return out


def dense_motion(robot: TendonRobot, path: Any, max_body_step: float = 1e-3) -> DenseMotion:
    """The states checked along a commanded path (see :func:`densify_path`), with the
    nominal bodies there. A few batched solves: the waypoints (cold), then, until no step
    exceeds ``max_body_step``, the segments whose body moves too far, re-spaced by the
    body motion measured along them (warm-started from the nearest solved state).
    """
    p = _check_path(robot, path)
    h = float(max_body_step)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"max_body_step={max_body_step!r}: must be a positive length in metres")
    u = np.arange(len(p), dtype=np.float64)  # path positions of the solved states
    solution = robot.solve_displacements(p, check_limits=False)
    bodies = robot.body_vertices(solution)
    moves = np.abs(np.diff(p, axis=0)).max(axis=1)  # [W - 1] m, largest tendon change
    gain = _gain(robot, _steps(bodies), moves)
    for round_ in range(_REFINE_ROUNDS + 1):
        inside = [(u >= k) & (u <= k + 1) for k in range(len(moves))]
        plans = {
            k: _respaced(u[m], _steps(bodies[m]), moves[k], h, gain) for k, m in enumerate(inside)
        }
        plans = {k: new for k, new in plans.items() if new is not None}
        if not plans:
            break
        if round_ == _REFINE_ROUNDS:
            raise RuntimeError(
                f"densify_path: the nominal body still moves more than max_body_step={h} m "
                f"between checked states after {_REFINE_ROUNDS} refinements (does it jump?)"
            )
        new = np.concatenate(list(plans.values()))
        init = solution[_nearest(u, new, _numpy(solution.converged).astype(bool))]
        warm = bool(_numpy(init.converged).all())  # else cold: a failed iterate is no start
        solved = robot.solve_displacements(
            _at(p, new), init=init if warm else None, check_limits=False
        )
        kept = ~np.any([(u > k) & (u < k + 1) for k in plans], axis=0)
        order = np.argsort(np.concatenate([u[kept], new]), kind="stable")
        u = np.concatenate([u[kept], new])[order]
        solution = _cat([solution[kept], solved])[order]
        bodies = np.concatenate([bodies[kept], robot.body_vertices(solved)])[order]
    segment = np.ceil(u).astype(np.int64)  # u in (k - 1, k]: on the move to path[k]
    within = _numpy(solution.within_limits).astype(bool)
    return DenseMotion(_at(p, u), segment, u - segment + 1.0, bodies, solution, within)


def _respaced(
    u: np.ndarray, steps: np.ndarray, move: float, h: float, gain: float
) -> np.ndarray | None:
    """New interior positions of a segment solved at ``u`` (None: it is done). Spaced
    evenly in the measured body motion (the sum of its steps), ``ceil(1.05 motion / h)``
    pieces (5 % spare: the motion is measured at the current spacing); where a body is
    unknown (an unconverged solve), evenly in displacement, ``ceil(move * gain / h)``."""
    if not np.isfinite(steps).all():
        pieces = math.ceil(move * gain / h)
        return np.linspace(u[0], u[-1], pieces + 1)[1:-1] if pieces > len(steps) else None
    if steps.max() <= h:
        return None
    motion = np.concatenate([[0.0], np.cumsum(steps)])
    pieces = max(len(steps) + 1, math.ceil(1.05 * motion[-1] / h))
    return np.interp(np.linspace(0.0, motion[-1], pieces + 1), motion, u)[1:-1]


def _nearest(u: np.ndarray, new: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """For each of the positions ``new``, the nearer solved neighbour in ``u`` (sorted),
    the other one where the nearer did not converge."""
    right = np.clip(np.searchsorted(u, new), 1, len(u) - 1)
    left = right - 1
    near = np.where(new - u[left] <= u[right] - new, left, right)
    far = left + right - near
    return np.where(ok[near], near, far)


def _gain(robot: TendonRobot, steps: np.ndarray, moves: np.ndarray) -> float:
    """Body motion (m) per metre of the largest tendon change, to space states where the
    nominal body is unknown: twice the largest ratio between the path's solved waypoints,
    else a bound for constant-curvature bending (angle = displacement / offset, a body
    point within ``L + disk radius`` of the base) times the tendon count."""
    known = np.isfinite(steps) & (moves > 0)
    if known.any() and (steps[known] > 0).any():
        return 2.0 * float((steps[known] / moves[known]).max())
    reach = robot.length + max(robot.disk_radius, robot.backbone_radius)
    return robot.n_tendons * reach / min(t.offset for t in robot.tendons)


def densify_path(robot: TendonRobot, path: Any, max_body_step: float = 1e-3) -> np.ndarray:
    """The commanded states at which a motion along ``path`` is checked.

    Args:
        robot: the robot (its nominal body measures the motion).
        path: ``[W, T]`` m, commanded displacements visited in order along straight
            segments, within the robot's displacement limits.
        max_body_step: the most any body vertex of the nominal (commanded = effective)
            robot moves between consecutive returned states, m.

    Returns:
        ``[W', T]`` m: the waypoints (exactly) and states on every segment between them,
        spaced by the nominal body's motion (steps of about 0.95 ``max_body_step``). Where
        a nominal solve does not converge the body is unknown, and the segment is spaced
        in displacement by a bound on the body's motion per metre of tendon change.
    """
    return dense_motion(robot, path, max_body_step).states


# ----------------------------------------------------------------------------- rollouts
@dataclass
class MotionRollouts:
    """``R`` rollouts of the simulated robot along a checked motion.

    Attributes:
        motion: the checked states (:class:`DenseMotion`).
        collided: ``[R]`` bool, some checked state's body collided (with a converged solve).
        converged: ``[R]`` bool, every checked state's rod solve converged.
        first_collision: ``[R]`` int, index in ``motion.states`` of the first colliding
            state (-1: none).
        starts: ``[R, T]`` m, the commanded start configurations (NaN rows for the
            deterministic robot, whose start does not matter).
    """

    motion: DenseMotion
    collided: np.ndarray
    converged: np.ndarray
    first_collision: np.ndarray
    starts: np.ndarray

    def rate(self, confidence: float = 0.95) -> RateEstimate:
        """Colliding among the converged rollouts, unconverged ones counted apart."""
        ok, k = self.converged, int((self.collided & self.converged).sum())
        return RateEstimate.from_counts(
            k, int(ok.sum()), n_unconverged=int((~ok).sum()), confidence=confidence
        )


def draw_starts(robot: TendonRobot, n: int, rng: np.random.Generator) -> np.ndarray:
    """``[n, T]`` m start configurations: uniform in the displacement box, each drawn again
    (up to 20 times) while its nominal solve does not converge or exceeds the tension limit
    (the data protocol's feasibility rule, without its grid)."""
    lo, hi = (_numpy(v).astype(np.float64) for v in robot.displacement_limits)
    starts = rng.uniform(lo, hi, size=(int(n), robot.n_tendons))
    todo = np.arange(len(starts))
    for _ in range(_START_ROUNDS):
        sol = robot.solve_displacements(starts[todo], check_limits=False)
        todo = todo[~(_numpy(sol.converged) & _numpy(sol.within_limits)).astype(bool)]
        if todo.size == 0:
            return starts
        starts[todo] = rng.uniform(lo, hi, size=(todo.size, robot.n_tendons))
    log.warning(
        "draw_starts: %d of %d starts infeasible after %d draws", todo.size, n, _START_ROUNDS
    )
    return starts


class _Checker:
    """Collides rollout bodies with one environment: a :class:`BodyCollider` cut on the
    first finite shape it is given, and the :class:`PartMemory` of ``n`` rollouts."""

    def __init__(self, faces: np.ndarray, env: Environment, clearance: float, n: int) -> None:
        self.faces, self.env, self.clearance, self.n = faces, env, clearance, n
        self.collider: BodyCollider | None = None
        self.memory: PartMemory | None = None

    def __call__(self, vertices: np.ndarray, rows: np.ndarray) -> np.ndarray:
        if self.collider is None:
            finite = np.flatnonzero(np.isfinite(vertices).all(axis=(1, 2)))
            if finite.size == 0:
                return np.zeros(len(vertices), dtype=bool)
            self.collider = BodyCollider(self.faces, vertices[finite[0]])
            self.memory = self.collider.memory(self.n)
        return self.collider.collides(
            self.env, vertices, self.clearance, memory=self.memory, rows=rows
        )


def simulate_motion(
    robot: TendonRobot,
    path: Any,
    env: Environment,
    uncertainty: Any,
    *,
    n_rollouts: int = 200,
    clearance: float = 0.0,
    seed: int | None = 0,
    max_body_step: float = 1e-3,
    path_step: float = 1e-4,
    starts: Any = None,
) -> MotionRollouts:
    """Roll the simulated robot along a commanded motion (module docstring).

    Args:
        robot: the robot.
        path: ``[W, T]`` m, commanded displacements visited in order along straight
            segments (``W >= 1``), within the displacement limits.
        env: the environment (robot-base frame).
        uncertainty: a :class:`HysteresisConfig` or its mapping (``conf/uncertainty/``);
            ``None`` or a deterministic config: the deterministic robot, whose every
            rollout is the nominal body along the checked states, so it is evaluated once
            (``R = 1``).
        n_rollouts: ``R``, independent rollouts.
        clearance: a body vertex closer than this to the surface collides, m.
        seed: seeds the starts, the initial play states and the trial noise (separate
            streams); ``None``: fresh entropy.
        max_body_step: the checked states' spacing, see :func:`densify_path`, m.
        path_step: sampling of the commanded motion for the play operators, m.
        starts: ``[R, T]`` m, commanded start configurations (``None``: :func:`draw_starts`).

    Returns:
        :class:`MotionRollouts`; its :meth:`~MotionRollouts.rate` is the collision rate.
    """
    config = (
        None if uncertainty is None else build(HysteresisConfig, uncertainty, field="uncertainty")
    )
    if not clearance >= 0:
        raise ValueError(f"clearance={clearance!r}: must be >= 0 (metres)")
    if not (math.isfinite(path_step) and path_step > 0):
        raise ValueError(f"path_step={path_step!r}: must be a positive length in metres")
    r = int(n_rollouts)
    if r < 1:
        raise ValueError(f"n_rollouts={n_rollouts!r}: must be >= 1")
    motion = dense_motion(robot, path, max_body_step)
    if config is None or config.deterministic:
        n = len(motion.states)
        hits = _Checker(robot.body_faces(), env, clearance, n)(motion.vertices, np.arange(n))
        converged = np.array([np.isfinite(motion.vertices).all()])
        first = np.array([np.argmax(hits) if hits.any() else -1])
        return MotionRollouts(
            motion, hits.any(keepdims=True), converged, first, np.full((1, robot.n_tendons), np.nan)
        )
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)]
    starts = draw_starts(robot, r, streams[0]) if starts is None else np.asarray(starts, float)
    if starts.shape != (r, robot.n_tendons) or not np.isfinite(starts).all():
        raise ValueError(f"starts: expected finite [{r}, {robot.n_tendons}] m, got {starts.shape}")
    collide = _Checker(robot.body_faces(), env, clearance, r)
    collided, converged, first = _roll(
        robot, config, motion, starts, streams[1:], collide, path_step
    )
    return MotionRollouts(motion, collided, converged, first, starts)


def _roll(
    robot: TendonRobot,
    config: HysteresisConfig,
    motion: DenseMotion,
    starts: np.ndarray,
    rngs: list[np.random.Generator],
    collide: _Checker,
    path_step: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rollouts' loop over the checked states: (collided, converged, first collision)."""
    r, t = starts.shape
    states = motion.states
    hyst = TendonHysteresis(dataclasses.replace(config, trial_noise_std=0.0), t)
    hyst.reset(starts, rngs[0])
    hyst.drive(straight_path(starts, np.repeat(states[:1], r, axis=0), path_step))
    noise = rngs[1].normal(0.0, config.trial_noise_std, size=(motion.waypoints.size, r, t))
    alive = np.ones(r, dtype=bool)  # every solve so far converged
    collided = np.zeros(r, dtype=bool)
    first = np.full(r, -1)
    ok0 = bool(_numpy(motion.start.converged)[0])
    init = motion.start[np.zeros(r, dtype=np.int64)] if ok0 else None
    for i, command in enumerate(states):
        target = np.repeat(command[None], r, axis=0)
        if i > 0:
            hyst.drive(straight_path(np.repeat(states[i - 1 : i], r, axis=0), target, path_step))
        k, s = int(motion.segment[i]), float(motion.fraction[i])
        eps = noise[0] if k == 0 else (1.0 - s) * noise[k - 1] + s * noise[k]
        rows = np.flatnonzero(alive)
        if rows.size == 0:
            break
        sol = robot.solve_displacements(
            hyst.effective(target)[rows] + eps[rows], init=init, check_limits=False
        )
        ok = _numpy(sol.converged).astype(bool)
        alive[rows[~ok]] = False
        ask = ok & ~collided[rows]
        if ask.any():
            hit = collide(robot.body_vertices(sol[ask]), rows[ask])
            collided[rows[ask][hit]] = True
            first[rows[ask][hit]] = i
        init = sol[ok] if ok.any() else None
    return collided, alive, first


def simulated_collision_rate(
    robot: TendonRobot,
    path: Any,
    env: Environment,
    uncertainty: Any,
    *,
    n_rollouts: int = 200,
    clearance: float = 0.0,
    seed: int | None = 0,
    confidence: float = 0.95,
    **options: Any,
) -> RateEstimate:
    """The simulated robot's collision rate along a commanded motion (module docstring).

    The arguments are :func:`simulate_motion`'s (``options``: ``max_body_step``,
    ``path_step``, ``starts``), plus the interval's ``confidence``.

    Returns:
        :class:`~tdcr_mdn.planning.stats.RateEstimate`: ``k`` colliding of ``n`` rollouts
        whose every solve converged, ``n_unconverged`` counted apart, Clopper-Pearson
        interval. ``uncertainty=None``: ``n = 1`` and ``p`` is 0 or 1, the nominal body's
        answer along the checked states.
    """
    rollouts = simulate_motion(
        robot,
        path,
        env,
        uncertainty,
        n_rollouts=n_rollouts,
        clearance=clearance,
        seed=seed,
        **options,
    )
    return rollouts.rate(confidence)
