"""The report of a plan and the metrics of its tasks, from the task records.

:func:`summarize` aggregates the records of :func:`tdcr_mdn.planning.pipeline.run_task`
into the DVC metrics (``reports/plan.json``, completed by :func:`plan_summary`);
:func:`task_params`, :func:`task_metrics` and :func:`task_curves` are what a task's run
records (``plan/...`` keys). Records in, plain dicts out.

Every ``point_bound`` here is the paper's bound on the probability that a point drawn
from a waypoint's predicted mixture lies outside free space (``point_bound`` of a
trajectory: the paper's ``1 - prod(1 - p_t)``; ``point_bound_sum``: the union bound
``min(1, sum p_t)``), not the probability that the robot collides; ``collision_rate`` is
the simulated robot's.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tdcr_mdn.planning.environment import Environment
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


def task_curves(record: Mapping[str, Any]) -> list[tuple[str, float, int]]:
    """A task's curves as ``(key, value, step)``: the optimisers' trajectory point bound
    (paper form) before the first iteration (step 0) and after each one
    (``plan/point_bound_history/<method>``); none when the task is unsolved."""
    if not record["solved"]:
        return []
    traj = record["trajectories"]
    return [
        (f"plan/point_bound_history/{method}", float(value), step)
        for method in ("bo", "random")
        for step, value in enumerate(traj[method]["point_bound_history"])
    ]


def task_metrics(record: Mapping[str, Any]) -> dict[str, float]:
    """A task's metrics (``plan/...``) from its :func:`run_task` record."""
    m: dict[str, float] = {
        "plan/solved": float(record["solved"]),
        "plan/planning_time_s": record["planning"]["time_s"],
        "plan/roadmap_vertices": record["planning"]["roadmap_vertices"],
    }
    if not record["solved"]:
        return m
    traj = record["trajectories"]
    m["plan/n_waypoints"] = len(traj["initial"]["waypoints"])
    m["plan/point_bound_ms_per_config"] = record["point_bound_ms_per_config"]
    for name in TRAJECTORIES:
        m[f"plan/point_bound/{name}"] = traj[name]["point_bound"]
        m[f"plan/point_bound_sum/{name}"] = traj[name]["point_bound_sum"]
    for name in ("bo", "random"):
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
        m[f"plan/collision_rate/{name}"] = roll["collision_rate"]
        m[f"plan/interior_collision_rate/{name}"] = roll["interior_collision_rate"]
        m[f"plan/unconverged/{name}"] = roll["unconverged"]
    return m


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "median": None}
    return {"mean": float(v.mean()), "median": float(np.median(v))}


def summarize(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """DVC metrics of a task set from its :func:`run_task` records.

    Point bounds (both trajectory forms) and collision rates are aggregated over the
    solved tasks; ``bo_vs_random`` compares the paper form, which the optimisers lower.
    ``monte_carlo`` pools the checks of each trajectory over the tasks, and of every
    trajectory under ``all`` (:func:`tdcr_mdn.planning.validation.pool_checks`: the
    exact binomial and the importance-sampling tests, their level and their
    violation counts), with the number of trajectories whose own pooled tests rejected.
    """
    solved = [r for r in records if r.get("solved")]
    out: dict[str, Any] = {
        "n_tasks": len(records),
        "tasks_solved": len(solved),
        "success_rate": len(solved) / len(records) if records else 0.0,
    }
    for form in ("point_bound", "point_bound_sum"):
        out[form] = {
            name: _stats([r["trajectories"][name][form] for r in solved]) for name in TRAJECTORIES
        }
    bo, rnd, init = (
        np.array([r["trajectories"][name]["point_bound"] for r in solved])
        for name in ("bo", "random", "initial")
    )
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
    out["monte_carlo"] = _monte_carlo(solved)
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
        "point_bound_ms_per_config": _stats([r["point_bound_ms_per_config"] for r in solved]),
        "planning_s": _stats([r["planning"]["time_s"] for r in records]),
        "bo_s": _stats([r["trajectories"]["bo"]["time_s"] for r in solved]),
        "random_s": _stats([r["trajectories"]["random"]["time_s"] for r in solved]),
        "monte_carlo_s": _stats([r.get("monte_carlo_s") for r in solved]),
        "rollouts_s": _stats([r.get("rollouts_s") for r in solved]),
        "task_s": _stats([r.get("wall_s") for r in solved]),
    }
    return out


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
            "plan_key": plan_key,
            "wall_s": wall_s,
        }
    )
    log.info(
        "plan %s: %d/%d solved, mean trajectory point bound %s -> BO %s / random %s",
        env.name,
        summary["tasks_solved"],
        summary["n_tasks"],
        summary["point_bound"]["initial"]["mean"],
        summary["point_bound"]["bo"]["mean"],
        summary["point_bound"]["random"]["mean"],
    )
    return summary
