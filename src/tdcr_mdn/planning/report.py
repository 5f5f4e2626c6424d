"""The report of a plan and the metrics of its tasks, from the task records.

:func:`summarize` aggregates the records of :func:`tdcr_mdn.planning.pipeline.run_task`
into the DVC metrics (``reports/plan.json``, completed by :func:`plan_summary`);
:func:`task_params`, :func:`task_metrics` and :func:`task_curves` are what a task's run
records (``plan/...`` keys). Records in, plain dicts out.

Three numbers per trajectory, never to be confused: ``point_bound`` is the paper's bound on
the probability that a point drawn from a waypoint's predicted mixture lies outside free
space (of a trajectory: the paper's ``1 - prod(1 - p_t)``; ``point_bound_sum``: the union
bound ``min(1, sum p_t)``), not the probability that the robot collides; ``p_robot`` is the
risk model's probability that the robot's body comes within the clearance somewhere along
the motion; ``simulated`` is the simulated robot's collision rate along the motion (the
truth ``p_robot`` is validated against).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tdcr_mdn.planning.compare import paired_comparison
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.stats import RateEstimate
from tdcr_mdn.planning.validation import TRAJECTORIES, pool_checks

log = logging.getLogger(__name__)


def task_params(record: Mapping[str, Any]) -> dict[str, Any]:
    """A task's identity (its run's params) from its :func:`run_task` record: name, start
    and goal (m, rounded to 1e-9) and the planner's status."""
    task = record["task"]
    return {
        "task": task["name"],
        "start": [round(v, 9) for v in task["start"]],
        "goal": [round(v, 9) for v in task["goal"]],
        "planning_status": record["planning"]["status"],
    }


def task_started_ms(record: Mapping[str, Any], now_s: float | None = None) -> int:
    """When a task's work began (ms since the epoch), for its run: ``now_s`` (the time it is
    logged, default now) less the task's wall time, so the run shows how long the task
    took (a task read from the cache shows the time it took when it was computed)."""
    planning, wall_s = record["planning"], record.get("wall_s")
    if wall_s is None:  # an unsolved task: its planning and its solvability runs
        wall_s = planning.get("wall_s", planning.get("time_s", 0.0))
        wall_s += planning.get("solvability_time_s", 0.0)
    now_s = time.time() if now_s is None else float(now_s)
    return int(1000 * (now_s - float(wall_s)))


def _methods(record: Mapping[str, Any]) -> list[str]:
    return [m for m in TRAJECTORIES if m != "initial" and m in record.get("trajectories", {})]


def task_curves(record: Mapping[str, Any]) -> list[tuple[str, float, int]]:
    """A task's curves as ``(key, value, step)``: each optimiser's objective (seed 0)
    before the first iteration (step 0) and after each one
    (``plan/objective_history/<method>``); none when the task is unsolved."""
    if not record["solved"]:
        return []
    traj = record["trajectories"]
    return [
        (f"plan/objective_history/{method}", float(value), step)
        for method in _methods(record)
        for step, value in enumerate(traj[method]["objective_history"])
    ]


def task_metrics(record: Mapping[str, Any]) -> dict[str, float]:
    """A task's metrics (``plan/...``) from its :func:`run_task` record."""
    m: dict[str, float] = {
        "plan/solved": float(record["solved"]),
        "plan/planning_time_s": record["planning"]["time_s"],
        "plan/roadmap_vertices": record["planning"]["roadmap_vertices"],
    }
    if record["planning"].get("solvable") is not None:
        m["plan/solvable"] = float(record["planning"]["solvable"])
    if not record["solved"]:
        return m
    traj = record["trajectories"]
    m["plan/n_waypoints"] = len(traj["initial"]["waypoints"])
    m["plan/point_bound_ms_per_config"] = record["point_bound_ms_per_config"]
    for name, t in traj.items():
        m[f"plan/point_bound/{name}"] = t["point_bound"]
        m[f"plan/point_bound_sum/{name}"] = t["point_bound_sum"]
        m[f"plan/p_robot/{name}"] = t["p_robot"]["p"]
    for name in _methods(record):
        m[f"plan/optimization_time_s/{name}"] = traj[name]["time_s"]
        m[f"plan/n_evaluations/{name}"] = traj[name]["n_evaluations"]
    for name, check in record.get("monte_carlo", {}).items():
        head = f"plan/monte_carlo/{name}"
        m[f"{head}/waypoint_violations"] = check["waypoint_violations"]
        m[f"{head}/importance_violations"] = check["importance_violations"]
        m[f"{head}/trajectory_estimate"] = check["trajectory_estimate"]
        for test in ("binomial", "importance"):
            if check[test]["p_value"] is not None:  # None: no waypoint tested
                m[f"{head}/{test}_p_value"] = check[test]["p_value"]
    for name, roll in record.get("rollouts", {}).items():
        m[f"plan/simulated/{name}"] = roll["p"]
        m[f"plan/unconverged/{name}"] = roll["n_unconverged"]
    return m


def _stats(values: Sequence[float | None]) -> dict[str, float | None]:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "median": None, "n": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "n": int(v.size)}


def seed_runs(record: Mapping[str, Any], method: str) -> list[Mapping[str, Any]]:
    """Every seed's result of ``method`` on a solved task (``seeds``, or the seed-0
    trajectory of a record without them)."""
    runs = record.get("seeds", {}).get(method)
    return list(runs) if runs else [record["trajectories"][method]]


def final_value(run: Mapping[str, Any], objective: str) -> float:
    """The reported value of the quantity a run lowered: ``P_robot`` (a fresh estimate)
    or the trajectory point bound."""
    return float(run["p_robot"]["p"] if objective == "p_robot" else run["point_bound"])


def comparisons(records: Sequence[Mapping[str, Any]], objective: str) -> dict[str, Any]:
    """BO against each baseline, paired over every (solved task, seed) with both
    (:func:`tdcr_mdn.planning.compare.paired_comparison`: ``a`` is BO), on the reported
    value of ``objective``, with both sides' evaluation counts."""
    solved = [r for r in records if r.get("solved")]
    methods = sorted({m for r in solved for m in _methods(r)} - {"bo"})
    out: dict[str, Any] = {"objective": objective}
    for other in methods:
        pairs = [
            (final_value(a, objective), final_value(b, objective), a, b)
            for r in solved
            if other in r["trajectories"]
            for a, b in zip(seed_runs(r, "bo"), seed_runs(r, other), strict=True)
        ]
        test = paired_comparison([p[0] for p in pairs], [p[1] for p in pairs])
        test["evaluations"] = {
            "bo": _stats([p[2]["n_evaluations"] for p in pairs]),
            other: _stats([p[3]["n_evaluations"] for p in pairs]),
        }
        out[f"bo_vs_{other}"] = test
    return out


def _pooled_rate(rates: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Rollout estimates of several trajectories: their mean rate, and all rollouts pooled
    (``k`` of ``n`` with the exact interval)."""
    pooled = RateEstimate.from_counts(sum(r["k"] for r in rates), sum(r["n"] for r in rates))
    return {
        **_stats([r["p"] for r in rates]),
        "pooled": {"p": pooled.p, "lower": pooled.lower, "upper": pooled.upper},
        "trajectories": len(rates),
        "n_rollouts": int(sum(r["n"] for r in rates)),
        "n_unconverged": int(sum(r["n_unconverged"] for r in rates)),
    }


def _table(solved: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per trajectory (``initial`` and each method over every seed): the mean point bound
    (both forms), ``P_robot``, and the simulated rate where it was rolled out (seed 0)."""
    names = ["initial", *sorted({m for r in solved for m in _methods(r)}, key=TRAJECTORIES.index)]
    table: dict[str, Any] = {}
    for name in names:
        runs = [
            run
            for r in solved
            if name in r["trajectories"]
            for run in ([r["trajectories"]["initial"]] if name == "initial" else seed_runs(r, name))
        ]
        rolled = [r["rollouts"][name] for r in solved if name in r.get("rollouts", {})]
        table[name] = {
            "point_bound": _stats([x["point_bound"] for x in runs]),
            "point_bound_sum": _stats([x["point_bound_sum"] for x in runs]),
            "p_robot": _stats([x["p_robot"]["p"] for x in runs]),
            "simulated": _pooled_rate(rolled) if rolled else None,
        }
    return table


def summarize(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """DVC metrics of a task set from its :func:`run_task` records.

    ``tasks_solvable`` counts the tasks the planner solved or the long-budget run did
    (``undecided``: not tried), and ``success_rate`` is solved / solvable. ``table`` gives
    initial -> optimised for every method (all seeds): point bound, ``P_robot`` and the
    simulated robot's rate; ``comparisons`` tests BO against the baselines on the quantity
    they lowered. ``monte_carlo`` pools the point bound's checks of each trajectory over
    the tasks, and of every trajectory under ``all``
    (:func:`tdcr_mdn.planning.validation.pool_checks`).
    """
    solved = [r for r in records if r.get("solved")]
    verdicts = [r["planning"].get("solvable") for r in records]
    solvable = sum(v is True for v in verdicts)
    objectives = {r.get("objective", "point_bound") for r in solved}
    if len(objectives) > 1:
        raise ValueError(f"plan records optimise different objectives: {sorted(objectives)}")
    objective = objectives.pop() if objectives else None
    out: dict[str, Any] = {
        "n_tasks": len(records),
        "tasks_solved": len(solved),
        "tasks_solvable": solvable,
        "tasks_undecided": sum(v is None for v in verdicts),
        "success_rate": len(solved) / solvable if solvable else None,
        "objective": objective,
        "table": _table(solved),
        "comparisons": comparisons(solved, objective) if solved else {},
        "endpoints": _endpoint_margins(records),
        "monte_carlo": _monte_carlo(solved),
    }
    out["timing"] = {
        "point_bound_ms_per_config": _stats([r["point_bound_ms_per_config"] for r in solved]),
        "planning_s": _stats([r["planning"]["time_s"] for r in records]),
        **{
            f"{m}_s": _stats([run["time_s"] for r in solved for run in seed_runs(r, m)])
            for m in sorted({m for r in solved for m in _methods(r)})
        },
        "monte_carlo_s": _stats([r.get("monte_carlo_s") for r in solved]),
        "rollouts_s": _stats([r.get("rollouts_s") for r in solved]),
        "task_s": _stats([r.get("wall_s") for r in solved]),
    }
    return out


def _endpoint_margins(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Start and goal: the nominal body's clearance, the hysteresis spread, and the least
    clearance minus spread over the task set (m; > 0: every endpoint clears its spread)."""
    ends = [r["endpoints"] for r in records if "endpoints" in r]
    clearance = [c for e in ends for c in e["clearance"]]
    spread = [s for e in ends for s in e["spread"]]
    margin = [c - s for c, s in zip(clearance, spread, strict=True)]
    return {
        "clearance": _stats(clearance),
        "spread": _stats(spread),
        "least_margin": float(np.nanmin(margin)) if margin else None,
    }


def _monte_carlo(solved: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The Monte Carlo checks of the solved tasks pooled per trajectory and over all."""
    by_name = {
        name: [r["monte_carlo"][name] for r in solved if name in r.get("monte_carlo", {})]
        for name in TRAJECTORIES
    }
    groups = {**by_name, "all": [c for checks in by_name.values() for c in checks]}
    out: dict[str, Any] = {}
    for name, checks in groups.items():
        if not checks:
            continue
        alphas = {float(c["alpha"]) for c in checks}
        if len(alphas) > 1:
            raise ValueError(f"monte_carlo: checks at different levels {sorted(alphas)}")
        out[name] = {
            **pool_checks(checks, alphas.pop()),
            "trajectories": len(checks),
            "trajectories_rejected": {
                test: int(sum(c[test]["rejected"] for c in checks))
                for test in ("binomial", "importance")
            },
        }
    return out


def plan_summary(
    records: Sequence[Mapping[str, Any]],
    env: Environment,
    network: Any,
    model_uri: str,
    reused: int,
    plan_key: str,
    wall_s: float,
) -> dict[str, Any]:
    """The plan's report (``reports/plan.json``): :func:`summarize` of the records and what
    the plan ran on.

    Args:
        records: the task records (``tdcr_mdn.planning.pipeline.run_tasks``).
        env: the environment (``env``, ``env_triangles``).
        network: the model (``n_components``); ``model_uri``: where it came from.
        reused: tasks reused from the cache (``skipped_finished``).
        plan_key: the task set's key (``tdcr_mdn.planning.cache.PlanKeys.plan``).
        wall_s: the plan's wall-clock time, s.
    """
    summary = summarize(records)
    summary.update(
        {
            "env": env.name,
            "env_triangles": env.n_triangles,
            "model_uri": model_uri,
            "n_components": network.n_components,
            "skipped_finished": reused,
            # tasks whose roadmap the PRM's time limit (a cap), not its milestone count, ended
            "planning_timeouts": sum(r["planning"]["status"] == "Timeout" for r in records),
            "plan_key": plan_key,
            "wall_s": wall_s,
        }
    )
    table = summary["table"]
    log.info(
        "plan %s: %d solved of %d solvable (%d tasks); mean P_robot %s; point bound %s",
        env.name,
        summary["tasks_solved"],
        summary["tasks_solvable"],
        summary["n_tasks"],
        " -> ".join(f"{k} {v['p_robot']['mean']}" for k, v in table.items()),
        " -> ".join(f"{k} {v['point_bound']['mean']}" for k, v in table.items()),
    )
    return summary


# the plan stage's headline metrics (tdcr_mdn.headline) of plan_summary's record
PLAN_HEADLINE = {
    "tasks": "n_tasks",
    "tasks_solvable": "tasks_solvable",
    "tasks_solved": "tasks_solved",
    "tasks_undecided": "tasks_undecided",
    "planning_timeouts": "planning_timeouts",
    "success_rate": "success_rate",
    **{
        f"{method}_{quantity}": f"table.{method}.{quantity}.mean"
        for method in ("initial", "bo", "random", "exhaustive")
        for quantity in ("point_bound", "p_robot")
    },
    "initial_rollouts": "table.initial.simulated.n_rollouts",
    "initial_rollout_collision_rate": "table.initial.simulated.pooled.p",
    "bo_rollouts": "table.bo.simulated.n_rollouts",
    "bo_rollout_collision_rate": "table.bo.simulated.pooled.p",
    "wall_s": "wall_s",
}
