"""``tdcr-bench plan`` cases ``robot_risk`` and ``task``: the planner's time per task and the
time of the robot's collision probability, on the trained models ``make run`` leaves.

For each environment, tasks are generated as ``tdcr-plan`` generates them (the planning
rule's endpoint test, a straight line that is not valid) and each task is planned with the
configured planner (the lazy PRM; one roadmap per environment, reused across its tasks).
On every solved task:

* ``robot_risk``: :meth:`~tdcr_mdn.planning.risk.RiskModel.collision_probability` of the
  planned trajectory (``n_waypoints`` of the planner, 20 by default) with ``risk_samples``
  realisations; best of ``repeats`` wall and CPU seconds;
* ``task``: the planner's wall time (an unsolved task gets ``tdcr-plan``'s long-budget
  solvability run, ``solvable``) and Bayesian optimisation of each objective in
  ``objectives`` (``p_robot``: the robot's collision probability, ``point_bound``: the
  paper's bound) for ``bo_iterations`` iterations, no evaluation budget; the record's
  ``task_s`` is the PRM and the optimisation together.

Without a trained MDN (the sweep summary or ``checkpoint``) or risk model, one
``skipped`` record says what is missing (run ``make run`` first).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from hydra.errors import InstantiationException
from hydra.utils import instantiate

from tdcr_mdn.bench.measure import best_of
from tdcr_mdn.config import to_plain
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.pipeline import PlanContext, build_context, check_network, solvability
from tdcr_mdn.planning.risk import RiskModel
from tdcr_mdn.planning.tasks import make_tasks
from tdcr_mdn.robot.robot import TendonRobot
from tdcr_mdn.tracking.artifacts import load_model, resolve_model

OBJECTIVES = ("p_robot", "point_bound")


def environment_or_skip(name: str, env_cfg: Mapping[str, Any]) -> Environment | dict[str, Any]:
    """The environment of ``env_cfg``, or a ``skipped`` record when its mesh file is absent."""
    try:
        return instantiate(env_cfg, _convert_="all")
    except (FileNotFoundError, InstantiationException) as err:
        # A real mesh outside the repository is absent (Hydra wraps the error).
        cause = err if isinstance(err, FileNotFoundError) else err.__cause__
        if not isinstance(cause, FileNotFoundError):
            raise
        return {"env": name, "skipped": str(cause)}


def _models(
    robot: TendonRobot,
    robot_cfg: Mapping[str, Any],
    checkpoint: Mapping[str, Any],
    sweeps_dir: str,
    risk_model: str,
    client: Any,
) -> tuple[Any, RiskModel, str] | str:
    """The trained MDN, the risk model and the MDN's URI, or why they are missing."""
    try:
        ref = resolve_model(checkpoint, sweeps_dir, client=client)
    except FileNotFoundError as err:
        return f"no trained MDN ({err}); run make run first"
    if not Path(risk_model).is_file():
        return f"no risk model at {risk_model}; run make run first"
    network = load_model(ref.uri)
    check_network(network, ref.uri, to_plain(robot_cfg), robot.n_tendons)
    return network, RiskModel.load(risk_model, robot=robot), ref.uri


def run_task_benchmark(
    envs: Mapping[str, Any],
    *,
    robot: Mapping[str, Any],
    planner: Mapping[str, Any],
    checkpoint: Mapping[str, Any],
    sweeps_dir: str,
    risk_model: str,
    cases: Sequence[str] = ("robot_risk", "task"),
    n_tasks: int = 5,
    seed: int = 0,
    risk_samples: int = 1000,
    repeats: int = 3,
    bo_iterations: int = 50,
    objectives: Sequence[str] = OBJECTIVES,
    client: Any = None,
) -> list[dict[str, Any]]:
    """Records of the ``robot_risk`` and ``task`` cases per environment and task.

    Args:
        envs: environment configs by name (``conf/env/``); an absent mesh is ``skipped``.
        robot, planner: the ``robot:`` and ``planner:`` groups (``conf/planner/``).
        checkpoint, sweeps_dir: which trained MDN (as ``tdcr-plan``'s).
        risk_model: the risk model file (``tdcr-train-risk``).
        cases: a subset of ``robot_risk``, ``task``.
        n_tasks, seed: tasks generated per environment, and their seed.
        risk_samples, repeats: realisations of the timed ``P_robot``; timed runs (best).
        bo_iterations, objectives: BO iterations per task and objective.
        client: the MLflow client (a registry model URI).
    """
    unknown = sorted(set(cases) - {"robot_risk", "task"}) + sorted(
        set(objectives) - set(OBJECTIVES)
    )
    if unknown:
        raise ValueError(
            f"bench.run: unknown cases/objectives {unknown}; allowed cases: "
            f"['robot_risk', 'task'], objectives: {list(OBJECTIVES)}"
        )
    solver = TendonRobot.from_config(to_plain(robot))
    models = _models(solver, robot, checkpoint, sweeps_dir, risk_model, client)
    if isinstance(models, str):
        return [{"case": "task", "skipped": models}]
    network, risk, uri = models
    records: list[dict[str, Any]] = [{"case": "models", "mdn": uri, "risk_model": risk_model}]
    for name, env_cfg in envs.items():
        env = environment_or_skip(str(name), env_cfg)
        if isinstance(env, dict):
            records.append({"case": "task", **env})
            continue
        parts = instantiate(to_plain(planner), _convert_="all")
        ctx = build_context(network, risk, env, solver, parts, None, {})
        spec = {"n_tasks": int(n_tasks), "seed": int(seed), "min_separation": 0.01}
        tasks = make_tasks(spec, ctx.validity, ctx.lower, ctx.upper, n_tendons=solver.n_tendons)
        for task in tasks:
            common = {"env": str(name), "task": task.name}
            records += _task_records(ctx, task, common, cases, objectives, risk_samples,
                                     repeats, bo_iterations)  # fmt: skip
    return records


def _task_records(
    ctx: PlanContext,
    task: Any,
    common: dict[str, Any],
    cases: Sequence[str],
    objectives: Sequence[str],
    risk_samples: int,
    repeats: int,
    bo_iterations: int,
) -> list[dict[str, Any]]:
    """The records of one task: plan it, time its ``P_robot`` and its optimisation."""
    t0 = time.perf_counter()
    path = ctx.plan(task.start, task.goal, lower=ctx.lower, upper=ctx.upper, validity=ctx.validity)
    prm_s = time.perf_counter() - t0
    if not path.solved:  # solvable? tdcr-plan's long-budget run decides
        return [{"case": "task", **common, "solved": 0.0, "prm_s": prm_s, **solvability(task, ctx)}]
    waypoints = np.asarray(path.waypoints, dtype=np.float64)
    out = []
    if "robot_risk" in cases:
        wall, cpu, est = best_of(
            lambda: ctx.risk.collision_probability(
                waypoints, ctx.env, clearance=ctx.validation.body_clearance,
                n_samples=int(risk_samples), seed=0,
                max_body_step=ctx.validation.max_body_step,
            ),
            int(repeats),
        )  # fmt: skip
        out.append(
            {
                "case": "robot_risk",
                **common,
                "waypoints": len(waypoints),
                "samples": int(risk_samples),
                "ms": 1e3 * wall,
                "cpu_ms": 1e3 * cpu,
                "p_robot": float(est.p),
            }
        )
    if "task" in cases:
        for objective in objectives:
            search = dataclasses.replace(ctx.search, objective=objective)
            octx = dataclasses.replace(ctx, search=search)
            t1 = time.perf_counter()
            result = octx.optimize(
                waypoints, objective=octx.objective(0, 0), validity=ctx.validity,
                lower=ctx.lower, upper=ctx.upper, method="bo", n_iterations=int(bo_iterations),
                max_evaluations=None, seed=ctx.optimizer_seed,
            )  # fmt: skip
            bo_s = time.perf_counter() - t1
            out.append(
                {
                    "case": "task",
                    **common,
                    "objective": objective,
                    "solved": 1.0,
                    "prm_s": prm_s,
                    "bo_s": bo_s,
                    "task_s": prm_s + bo_s,
                    "iterations": len(result.history) - 1,
                    "evaluations": int(result.n_evaluations),
                    "start": float(result.history[0]),
                    "end": float(result.history[-1]),
                }
            )
    return out
