"""``tdcr-plan``: plan, lower the robot's collision probability (or, in paper mode, the point
bound) and validate trajectories in one environment (usage: ``conf/plan.yaml``). Writes
``reports/plan.json``, ``reports/plan/`` and an MLflow parent run per task set (linked to its
model) with a child per task; finished tasks come from ``outputs.cache``."""

from __future__ import annotations

import contextlib
import time
from functools import partial
from typing import Any

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig

from tdcr_mdn.cli import CONF_DIR, one_run_at_a_time, register_configs
from tdcr_mdn.config import to_plain
from tdcr_mdn.headline import write_record
from tdcr_mdn.planning import pipeline, report
from tdcr_mdn.planning.cache import PlanKeys, plan_keys
from tdcr_mdn.planning.figures import FigureSettings
from tdcr_mdn.planning.risk import RiskModel
from tdcr_mdn.planning.tasks import TaskSetConfig, make_tasks
from tdcr_mdn.planning.validation import ValidationSettings
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.config import RobotSpec
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tdcr_mdn.threads import compute_threads
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.artifacts import ModelRef, load_model, resolve_model
from tdcr_mdn.tracking.lineage import link_model
from tdcr_mdn.tracking.runs import Tracker, metrics_of, params_of

register_configs(  # the schemas of the config groups this app composes
    {"validation": ValidationSettings, "tasks": TaskSetConfig, "figures": FigureSettings},
    robot=RobotSpec,
    uncertainty=HysteresisConfig,
)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Plan every task of the set; write the reports and the MLflow runs; return the summary."""
    with compute_threads(cfg.threads), one_run_at_a_time(cfg.outputs.dir, "tdcr-plan"):
        t0, robot = time.perf_counter(), TendonRobot.from_config(cfg.robot)
        tracker = Tracker.from_config(cfg.tracking)
        ref = resolve_model(
            cfg.checkpoint, cfg.paths.sweeps_dir, client=getattr(tracker, "client", None)
        )
        network = load_model(ref.uri, tracking_uri=cfg.tracking.uri)
        pipeline.check_network(network, ref.uri, to_plain(cfg.robot), robot.n_tendons)
        risk = RiskModel.load(cfg.risk_model, robot=robot, tracking_uri=cfg.tracking.uri)
        env, planner = (instantiate(cfg[k], _convert_="all") for k in ("env", "planner"))
        ctx = pipeline.build_context(
            network, risk, env, robot, planner, cfg.uncertainty, cfg.validation, cfg.fast_predictor
        )
        tasks = make_tasks(cfg.tasks, ctx.validity, ctx.lower, ctx.upper, n_tendons=robot.n_tendons)
        blocks = {k: to_plain(cfg[k]) for k in ("robot", "uncertainty", "planner", "validation")}
        keys = plan_keys(tasks, network=network, env=env, risk=risk, **blocks)
        parent = _open_parent(tracker, cfg, keys, ref, env.name)
        out, children = cfg.outputs, partial(_log_task, tracker, parent) if parent else None
        with tracker.finishing(parent) if parent else contextlib.nullcontext():
            records, reused = pipeline.run_tasks(
                tasks, keys.tasks, ctx, out.dir, out.cache, cfg.figures, children, force=cfg.force
            )
            wall_s = time.perf_counter() - t0
            summary = report.plan_summary(records, env, network, ref.uri, reused, keys.plan, wall_s)
            write_record(out.metrics, summary, report.PLAN_HEADLINE)
            if parent is not None:  # the summary's metrics (plan/...), itself, tasks and figure
                files = pipeline.task_set_files(out.dir)
                tracker.log_metrics(parent, metrics_of(summary, "plan"))
                tracker.log_dict(parent, summary, "plan.json")
                tracker.log_artifacts(
                    parent, [(files["tasks"], None), (files["summary"], "figures")]
                )
                summary["mlflow_parent_run_id"] = parent
        return summary


def _open_parent(
    tracker: Tracker | None, cfg: DictConfig, keys: PlanKeys, ref: ModelRef, env: str
) -> str | None:
    """The plan's parent run (found by its key, else created), linked to its model; or None."""
    if tracker is None:
        return None
    tags, key, start = {T.STAGE: "plan"}, {T.PLAN_KEY: keys.plan}, tracker.opened_ms
    parent, created = tracker.find_or_create(f"plan-{env}", key, tags=tags, start_time=start)
    link_model(tracker, parent, ref)
    if created:
        params = {k: to_plain(cfg[k]) for k in ("env", "planner", "tasks", "validation")}
        params.update(model={"uri": ref.uri, "sha256": keys.model_sha256})
        params.update(risk_model=str(cfg.risk_model), uncertainty={"name": cfg.uncertainty.name})
        tracker.log_params(parent, params_of(params))
    return parent


def _log_task(tracker: Tracker, parent: str, key: str, record: dict, files: list) -> None:
    """Log a task into its child run of ``parent``, unless that run has already finished."""
    if tracker.find_run({T.TASK_KEY: key, T.STATUS: "finished"}, parent_id=parent) is not None:
        return
    name, start = record["task"]["name"], report.task_started_ms(record)  # as long as the task
    run_id, _ = tracker.find_or_create(
        name, {T.TASK_KEY: key}, tags={T.STAGE: "plan-task"}, parent_id=parent, start_time=start
    )
    tracker.log_params(run_id, params_of(report.task_params(record)))
    tracker.log_metrics(run_id, report.task_metrics(record))
    tracker.log_points(run_id, report.task_curves(record))
    tracker.log_dict(run_id, record, "task.json")
    tracker.log_artifacts(run_id, [(file, "figures") for file in files])
    tracker.set_tags(run_id, {T.STATUS: "finished"})
    tracker.finish(run_id)


@hydra.main(config_path=str(CONF_DIR), config_name="plan", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
