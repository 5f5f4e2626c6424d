"""One planning task from start to end, and the summary of a task set.

:func:`run_task` plans the nominal trajectory with the PRM, bounds it, lowers the bound
with Bayesian optimisation and with the random-local-search baseline (same iteration
count, same initial trajectory and bounds), and validates the initial and the optimised
trajectories against Monte Carlo and the simulated robot. It returns a plain record
(JSON-ready: lists, floats) that :func:`summarize` aggregates into the DVC metrics.

Everything comes in as arguments (:class:`PlanContext`); nothing here reads configs,
files or the tracker.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from tdcr_mdn.planning.bound import collision_bound
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.prm import ConfigurationValidity
from tdcr_mdn.planning.tasks import Task
from tdcr_mdn.planning.validation import monte_carlo_check, simulate_rollouts
from tdcr_mdn.sim.hysteresis import HysteresisConfig

log = logging.getLogger(__name__)

TRAJECTORIES = ("initial", "bo", "random")


@dataclass(frozen=True)
class ValidationSettings:
    """How trajectories are validated (``conf/plan.yaml: validation``).

    Attributes:
        mc_samples: Monte Carlo samples per waypoint.
        mc_sigma: a waypoint is flagged when its bound is below the Monte Carlo estimate
            by more than this many standard errors.
        n_rollouts: simulated-robot rollouts per trajectory (0: no rollouts).
        rollout_trajectories: which trajectories are rolled out.
        path_step: sampling of the commanded segments for the hysteresis, m.
        body_clearance: margin the body mesh keeps from the surface, m.
        seed: seeds the Monte Carlo samples and the rollouts (per task, see run_task).
    """

    mc_samples: int = 10_000
    mc_sigma: float = 3.0
    n_rollouts: int = 50
    rollout_trajectories: tuple[str, ...] = ("initial", "bo")
    path_step: float = 1e-4
    body_clearance: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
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

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> ValidationSettings:
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"validation: unknown keys {sorted(unknown)}; allowed {sorted(known)}")
        items = dict(values)
        if "rollout_trajectories" in items:
            items["rollout_trajectories"] = tuple(str(v) for v in items["rollout_trajectories"])
        for key in ("mc_sigma", "path_step", "body_clearance"):
            if key in items:
                items[key] = float(items[key])
        for key in ("mc_samples", "n_rollouts", "seed"):
            if key in items:
                items[key] = int(items[key])
        return cls(**items)


@dataclass
class PlanContext:
    """What a task needs: the environment, the model, the robot and the planner.

    Attributes:
        env: the environment (robot-base frame).
        predict: ``d [B, T] m -> GaussianMixture`` (the MDN's prediction).
        validity: the planning rule (e.g. ``MixtureValidity``).
        lower, upper: ``[T]`` displacement limits, m.
        plan: ``(start, goal, *, lower, upper, validity) -> PlannedPath`` (partial plan_prm).
        optimize: ``(waypoints, *, bound_fn, validity, lower, upper, method,
            initial_bounds, seed) -> OptimizationResult`` (partial optimize_trajectory).
        robot: the simulated robot (``TendonRobot``) for the rollouts, or None.
        hysteresis: its tendon hysteresis.
        validation: :class:`ValidationSettings`.
        optimizer_seed: base seed of the optimisers (task ``i`` uses ``optimizer_seed + i``).
    """

    env: Environment
    predict: Callable[[np.ndarray], Any]
    validity: ConfigurationValidity
    lower: np.ndarray
    upper: np.ndarray
    plan: Callable[..., Any]
    optimize: Callable[..., Any]
    robot: Any = None
    hysteresis: HysteresisConfig | None = None
    validation: ValidationSettings = ValidationSettings()
    optimizer_seed: int = 0

    def bound(self, configurations: np.ndarray) -> np.ndarray:
        """Waypoint collision bounds: ``[B, T]`` m -> ``[B]``."""
        return collision_bound(self.predict(np.atleast_2d(configurations)), self.env)


def _ensure_three_waypoints(waypoints: np.ndarray) -> np.ndarray:
    """A 2-waypoint path (free straight line) gets its midpoint so it has one to move."""
    if len(waypoints) >= 3:
        return waypoints
    return np.stack([waypoints[0], 0.5 * (waypoints[0] + waypoints[-1]), waypoints[-1]])


def run_task(task: Task, ctx: PlanContext, *, index: int = 0) -> dict[str, Any]:
    """Plan, bound, optimise (BO and random) and validate one task.

    Args:
        task: the start and goal.
        ctx: :class:`PlanContext`.
        index: the task's position in its set (seeds the optimisers and the validation).

    Returns:
        A JSON-ready record: ``task``, ``solved``, ``planning`` (PRM status, time, roadmap),
        and when solved ``trajectories`` (``initial``/``bo``/``random``: waypoints
        ``[N][T]`` m, waypoint bounds, trajectory bound; the optimisers' bound histories,
        acceptances, evaluation counts and times), ``bound_ms_per_config``,
        ``monte_carlo`` and ``rollouts`` per validated trajectory.
    """
    t0 = time.perf_counter()
    path = ctx.plan(task.start, task.goal, lower=ctx.lower, upper=ctx.upper, validity=ctx.validity)
    record: dict[str, Any] = {
        "task": task.to_dict(),
        "solved": bool(path.solved),
        "planning": {
            "status": str(path.status),
            "time_s": float(path.planning_time),
            "wall_s": time.perf_counter() - t0,
            "roadmap_vertices": int(path.roadmap_vertices),
            "roadmap_edges": int(path.roadmap_edges),
            "simplified": bool(path.simplified),
            "n_waypoints": len(path.waypoints),
        },
    }
    if not path.solved:
        log.info("task %s: no path (%s)", task.name, path.status)
        return record
    waypoints = _ensure_three_waypoints(np.asarray(path.waypoints, dtype=np.float64))
    t_bound = time.perf_counter()
    initial_bounds = ctx.bound(waypoints)
    bound_s = time.perf_counter() - t_bound
    record["bound_ms_per_config"] = 1e3 * bound_s / len(waypoints)
    trajectories: dict[str, dict[str, Any]] = {
        "initial": {
            "waypoints": waypoints.tolist(),
            "waypoint_bounds": initial_bounds.tolist(),
            "bound": float(1.0 - np.prod(1.0 - initial_bounds)),
        }
    }
    final = {"initial": waypoints}
    for method in ("bo", "random"):
        t_opt = time.perf_counter()
        result = ctx.optimize(
            waypoints,
            bound_fn=ctx.bound,
            validity=ctx.validity,
            lower=ctx.lower,
            upper=ctx.upper,
            method=method,
            initial_bounds=initial_bounds,
            seed=ctx.optimizer_seed + index,
        )
        trajectories[method] = {
            "waypoints": result.waypoints.tolist(),
            "waypoint_bounds": result.waypoint_bounds.tolist(),
            "bound": result.final_bound,
            "history": result.history.tolist(),
            "accepted": result.accepted.tolist(),
            "n_evaluations": int(result.n_evaluations),
            "time_s": time.perf_counter() - t_opt,
        }
        final[method] = result.waypoints
    record["trajectories"] = trajectories

    settings = ctx.validation
    record["monte_carlo"] = {}
    t_mc = time.perf_counter()
    for name, wp in final.items():
        check = monte_carlo_check(
            ctx.predict(wp),
            ctx.env,
            n_samples=settings.mc_samples,
            sigma=settings.mc_sigma,
            seed=settings.seed + 1000 * index,
            bound=trajectories[name]["waypoint_bounds"],
        )
        record["monte_carlo"][name] = check.to_dict()
    record["monte_carlo_s"] = time.perf_counter() - t_mc

    record["rollouts"] = {}
    if ctx.robot is not None and ctx.hysteresis is not None and settings.n_rollouts > 0:
        t_roll = time.perf_counter()
        for name in settings.rollout_trajectories:
            # The same seed for every trajectory of the task: paired rollouts (the same
            # initial hysteresis states), so before/after differ by the trajectory only.
            rng = np.random.default_rng(np.random.SeedSequence(settings.seed, spawn_key=(index,)))
            rollouts = simulate_rollouts(
                ctx.robot,
                ctx.hysteresis,
                ctx.env,
                final[name],
                n_rollouts=settings.n_rollouts,
                rng=rng,
                path_step=settings.path_step,
                clearance=settings.body_clearance,
            )
            record["rollouts"][name] = rollouts.to_dict()
        record["rollouts_s"] = time.perf_counter() - t_roll
    record["wall_s"] = time.perf_counter() - t0
    log.info(
        "task %s: bound %.4g -> BO %.4g / random %.4g%s",
        task.name,
        trajectories["initial"]["bound"],
        trajectories["bo"]["bound"],
        trajectories["random"]["bound"],
        "".join(
            f", collision rate {k} {v['collision_rate']:.2f}" for k, v in record["rollouts"].items()
        ),
    )
    return record


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "median": None}
    return {"mean": float(v.mean()), "median": float(np.median(v))}


def summarize(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """DVC metrics of a task set from its :func:`run_task` records.

    Bounds and collision rates are aggregated over the solved tasks; ratios over the
    waypoints whose Monte Carlo estimate is positive.
    """
    solved = [r for r in records if r.get("solved")]
    out: dict[str, Any] = {
        "n_tasks": len(records),
        "tasks_solved": len(solved),
        "success_rate": len(solved) / len(records) if records else 0.0,
    }
    out["bound"] = {
        name: _stats([r["trajectories"][name]["bound"] for r in solved]) for name in TRAJECTORIES
    }
    bo = np.array([r["trajectories"]["bo"]["bound"] for r in solved])
    rnd = np.array([r["trajectories"]["random"]["bound"] for r in solved])
    init = np.array([r["trajectories"]["initial"]["bound"] for r in solved])
    with np.errstate(divide="ignore", invalid="ignore"):
        reduction = {
            name: _stats(list(np.where(init > 0, 1.0 - v / init, 0.0)))
            for name, v in (("bo", bo), ("random", rnd))
        }
    out["bo_vs_random"] = {
        "bo_lower": int((bo < rnd).sum()),
        "random_lower": int((rnd < bo).sum()),
        "ties": int((bo == rnd).sum()),
        "relative_reduction": reduction,
        "evaluations_bo": _stats([r["trajectories"]["bo"]["n_evaluations"] for r in solved]),
        "evaluations_random": _stats(
            [r["trajectories"]["random"]["n_evaluations"] for r in solved]
        ),
    }
    mc: dict[str, Any] = {}
    for name in TRAJECTORIES:
        checks = [r["monte_carlo"][name] for r in solved if name in r.get("monte_carlo", {})]
        bound = np.concatenate([np.asarray(c["bound"]) for c in checks] + [np.zeros(0)])
        estimate = np.concatenate([np.asarray(c["estimate"]) for c in checks] + [np.zeros(0)])
        hits = estimate > 0
        ratios = bound[hits] / estimate[hits]
        mc[name] = {
            "waypoints": len(bound),
            "waypoints_with_hits": int(hits.sum()),
            "violations": int(sum(c["violations"] for c in checks)),
            "ratio_median": float(np.median(ratios)) if ratios.size else None,
            "ratio_min": float(np.min(ratios)) if ratios.size else None,
            "trajectory_ratio": _stats([c["trajectory_ratio"] for c in checks]),
        }
    out["monte_carlo"] = mc
    rates: dict[str, Any] = {}
    for name in TRAJECTORIES:
        rolled = [r["rollouts"][name] for r in solved if name in r.get("rollouts", {})]
        if rolled:
            rates[name] = {
                **_stats([x["collision_rate"] for x in rolled]),
                "interior": _stats([x["interior_collision_rate"] for x in rolled]),
                "endpoints": _stats([x["endpoint_collision_rate"] for x in rolled]),
                "tasks": len(rolled),
                "n_rollouts": int(sum(x["n_rollouts"] for x in rolled)),
                "unconverged": int(sum(x["unconverged"] for x in rolled)),
            }
    out["collision_rate"] = rates
    out["timing"] = {
        "bound_ms_per_config": _stats([r["bound_ms_per_config"] for r in solved]),
        "planning_s": _stats([r["planning"]["time_s"] for r in records]),
        "bo_s": _stats([r["trajectories"]["bo"]["time_s"] for r in solved]),
        "random_s": _stats([r["trajectories"]["random"]["time_s"] for r in solved]),
        "monte_carlo_s": _stats([r.get("monte_carlo_s") for r in solved]),
        "rollouts_s": _stats([r.get("rollouts_s") for r in solved]),
        "task_s": _stats([r.get("wall_s") for r in solved]),
    }
    return out
