"""``tdcr-plan``: plan, optimise and validate trajectories under shape uncertainty.

    tdcr-plan                                    # the sweep's selected model, env=cavity
    tdcr-plan env=collapse tasks.n_tasks=20      # a real chest mesh
    tdcr-plan env=mesh env.path=my.stl model.uri=models:/tdcr-mdn/3 tasks.file=tasks.csv

For every task (``tdcr_mdn.planning.tasks``): the PRM's nominal trajectory, its collision
bound, Bayesian optimisation and the random baseline, Monte Carlo at every waypoint and
the simulated robot's collision rate (``tdcr_mdn.planning.pipeline.run_task``). Writes
``reports/plan.json`` (DVC metrics), ``reports/plan/`` (tasks, per-task records, figures)
and one MLflow parent run per task set with a child per task.

Resumable: a finished task is stored under ``outputs.cache`` keyed by the task and
everything that changes its result (model weights, environment triangles, robot,
uncertainty, planner, validation); a re-run skips it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.cli import CONF_DIR
from tdcr_mdn.threads import torch_threads

log = logging.getLogger(__name__)

CACHE_VERSION = 1  # bump when a task record changes meaning
TAG_STAGE = "tdcr.stage"
TAG_PLAN_KEY = "tdcr.plan_key"
TAG_TASK_KEY = "tdcr.task_key"
TAG_STATUS = "tdcr.status"
TAG_MODEL_URI = "tdcr.model_uri"
MLFLOW_PARENT_TAG = "mlflow.parentRunId"
_MLFLOW_SCHEMES = ("models:/", "runs:/", "mlflow-artifacts:/")


def _sha(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def _plain(cfg: Any) -> Any:
    return OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else cfg


# ---------------------------------------------------------------------- model
def resolve_model_uri(cfg: DictConfig) -> str:
    """``model.uri``; else the sweep summary's selected model; else the registry's latest."""
    if cfg.model.uri is not None:
        return str(cfg.model.uri)
    summary_path = Path(cfg.sweep_summary)
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        job = (summary.get("selection") or {}).get("job")
        row = (summary.get("jobs") or {}).get(job)
        if row is None:
            raise ValueError(f"{summary_path}: the sweep summary names no selected job")
        file = Path(str(row["model_dir"])) / "mdn.pt"
        if file.is_file():
            return str(file)
        if row.get("run_id") and cfg.tracking.enabled:
            return f"runs:/{row['run_id']}/checkpoints/mdn.pt"
        raise FileNotFoundError(
            f"{summary_path}: the selected model {file} is missing; retrain or set model.uri"
        )
    if cfg.tracking.enabled and cfg.model.registry:
        return f"models:/{cfg.model.registry}/latest"
    raise FileNotFoundError(
        f"model.uri is null and there is no sweep summary at {summary_path} (and tracking is "
        "off, so no registry): run `tdcr-train -m sweep=n_components` first or pass "
        "model.uri=<checkpoint or MLflow URI>"
    )


def load_model(cfg: DictConfig, robot_config: Mapping[str, Any], n_tendons: int) -> tuple[Any, str]:
    """The MDN for ``cfg.robot``; ValueError when it was trained for another robot."""

    uri = resolve_model_uri(cfg)
    if uri.startswith(_MLFLOW_SCHEMES):
        _tracking_client(cfg)
    try:
        from tdcr_mdn.tracking.registry import load_network

        network = load_network(uri)
    except FileNotFoundError as err:
        raise FileNotFoundError(f"model.uri={uri!r}: {err}") from None
    except ValueError as err:
        raise ValueError(f"model.uri={uri!r}: cannot load a model ({err})") from None
    if network.n_tendons != n_tendons:
        raise ValueError(
            f"model {uri!r} has n_tendons={network.n_tendons} but robot "
            f"{robot_config.get('name')!r} has {n_tendons} tendons: plan with the robot the "
            "model was trained for (robot=...) or another model (model.uri=...)"
        )
    if network.robot_config is not None:
        try:
            network.check_compatible(robot_config=dict(robot_config), source=f"model {uri!r}")
        except ValueError as err:
            raise ValueError(
                f"{err}; plan with the robot the model was trained for or pass another model.uri"
            ) from None
    else:
        log.warning("model %s records no robot config: cannot check it against robot", uri)
    return network, uri


def network_sha256(network: Any) -> str:
    """sha256 over the network's config and weights (identifies a model from any source)."""
    h = hashlib.sha256(json.dumps(network.config, sort_keys=True, default=str).encode())
    for name, tensor in sorted(network.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def environment_sha256(env: Any) -> str:
    h = hashlib.sha256(env.free_space.encode())
    h.update(np.ascontiguousarray(env.vertices).tobytes())
    h.update(np.ascontiguousarray(env.faces).tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------- tracking
def _tracking_client(cfg: DictConfig) -> Any:
    from mlflow.tracking import MlflowClient

    from tdcr_mdn.tracking.runs import setup_mlflow

    setup_mlflow(cfg.tracking.uri, cfg.tracking.experiment, cfg.tracking.artifact_location)
    return MlflowClient()


def _find_run(client: Any, experiment_id: str, tags: Mapping[str, str]) -> Any | None:
    filters = " and ".join(f"tags.`{k}` = '{v}'" for k, v in tags.items())
    runs = client.search_runs(
        [experiment_id], filter_string=filters, order_by=["attributes.start_time DESC"]
    )
    return runs[0] if runs else None


def _metrics(prefix: str, obj: Any) -> dict[str, float]:
    """Numeric leaves of nested dicts as ``{prefix/a/b: value}`` (None and lists dropped)."""
    out: dict[str, float] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            out.update(_metrics(f"{prefix}/{k}", v))
    elif isinstance(obj, bool | int | float) and obj is not None and np.isfinite(float(obj)):
        out[prefix] = float(obj)
    return out


def _log_metrics(client: Any, run_id: str, metrics: Mapping[str, float], step: int = 0) -> None:
    from mlflow.entities import Metric

    now = int(time.time() * 1000)
    items = [Metric(k, float(v), now, step) for k, v in metrics.items()]
    for i in range(0, len(items), 500):
        client.log_batch(run_id, metrics=items[i : i + 500])


def task_metrics(record: Mapping[str, Any]) -> dict[str, float]:
    """A child run's metrics (``plan/...``) from a task record."""
    m: dict[str, float] = {
        "plan/solved": float(record["solved"]),
        "plan/planning_time_s": record["planning"]["time_s"],
        "plan/roadmap_vertices": record["planning"]["roadmap_vertices"],
    }
    if not record["solved"]:
        return m
    traj = record["trajectories"]
    m["plan/n_waypoints"] = len(traj["initial"]["waypoints"])
    m["plan/bound_ms_per_config"] = record["bound_ms_per_config"]
    for name in ("initial", "bo", "random"):
        m[f"plan/collision_bound/{name}"] = traj[name]["bound"]
    for name in ("bo", "random"):
        m[f"plan/optimization_time_s/{name}"] = traj[name]["time_s"]
        m[f"plan/n_evaluations/{name}"] = traj[name]["n_evaluations"]
    for name, check in record.get("monte_carlo", {}).items():
        for key in ("ratio_median", "ratio_min", "trajectory_ratio", "violations",
                    "trajectory_estimate"):  # fmt: skip
            if check.get(key) is not None:
                m[f"plan/monte_carlo/{name}/{key}"] = check[key]
    for name, roll in record.get("rollouts", {}).items():
        m[f"plan/collision_rate/{name}"] = roll["collision_rate"]
        m[f"plan/interior_collision_rate/{name}"] = roll["interior_collision_rate"]
        m[f"plan/unconverged/{name}"] = roll["unconverged"]
    return m


def _log_child(
    client: Any,
    experiment_id: str,
    parent_id: str,
    key: str,
    record: Mapping[str, Any],
    files: list[Path],
) -> str:
    """Find or create the task's child run; log it unless it is already finished."""
    from mlflow.entities import Metric, Param

    found = _find_run(client, experiment_id, {TAG_TASK_KEY: key, MLFLOW_PARENT_TAG: parent_id})
    if found is not None and found.data.tags.get(TAG_STATUS) == "finished":
        return found.info.run_id
    name = record["task"]["name"]
    if found is None:
        run_id = client.create_run(
            experiment_id,
            run_name=name,
            tags={MLFLOW_PARENT_TAG: parent_id, TAG_TASK_KEY: key, TAG_STAGE: "plan-task"},
        ).info.run_id
    else:
        run_id = found.info.run_id
    have = client.get_run(run_id).data.params
    params = {
        "task": name,
        "start": json.dumps([round(v, 9) for v in record["task"]["start"]]),
        "goal": json.dumps([round(v, 9) for v in record["task"]["goal"]]),
        "planning_status": record["planning"]["status"],
    }
    new = [Param(k, v) for k, v in params.items() if k not in have]
    if new:
        client.log_batch(run_id, params=new)
    _log_metrics(client, run_id, task_metrics(record))
    if record["solved"]:
        now = int(time.time() * 1000)
        curve = [
            Metric(f"plan/bound_history/{name}", float(v), now, step)
            for name in ("bo", "random")
            for step, v in enumerate(record["trajectories"][name]["history"])
        ]
        for i in range(0, len(curve), 500):
            client.log_batch(run_id, metrics=curve[i : i + 500])
    client.log_dict(run_id, dict(record), "task.json")
    for file in files:
        if file.is_file():
            client.log_artifact(run_id, str(file), "figures")
    client.set_tag(run_id, TAG_STATUS, "finished")
    client.set_terminated(run_id, "FINISHED")
    return run_id


# ---------------------------------------------------------------------- figures
def _task_figures(
    cfg: DictConfig, ctx: Any, robot: Any, record: Mapping[str, Any], out_dir: Path
) -> list[Path]:
    """Bound-vs-iteration PNG and the 3-D scene (PNG + HTML) of a solved task."""
    import matplotlib.pyplot as plt

    from tdcr_mdn.io import atomic_savefig, atomic_write_text
    from tdcr_mdn.planning.figures import bound_history_figure, scene_figure, scene_plotly

    name = record["task"]["name"]
    traj = record["trajectories"]
    files = [out_dir / f"{name}_bound.png", out_dir / f"{name}_scene.png"]
    files.append(out_dir / f"{name}_scene.html")
    fig = bound_history_figure(
        {m: traj[m]["history"] for m in ("bo", "random")},
        title=f"{name}: trajectory bound, {ctx.env.name}",
    )
    atomic_savefig(fig, files[0], dpi=120)
    plt.close(fig)
    waypoints = {m: np.asarray(traj[m]["waypoints"]) for m in ("initial", "bo")}
    backbones = {}
    for m, wp in waypoints.items():
        sol = robot.solve_displacements(wp, check_limits=False)
        backbones[m] = sol.positions.detach().cpu().numpy()
    mixtures = {m: ctx.predict(wp) for m, wp in waypoints.items()}
    n_std = float(cfg.figures.n_std)
    bounds = ", ".join(f"{m} {traj[m]['bound']:.3g}" for m in ("initial", "bo", "random"))
    fig = scene_figure(
        ctx.env, backbones, mixtures["bo"], n_std=n_std, title=f"{name} (bound {bounds})"
    )
    atomic_savefig(fig, files[1], dpi=120)
    plt.close(fig)
    plotlyjs = cfg.figures.plotlyjs
    html = scene_plotly(
        ctx.env, backbones, mixtures, n_std=n_std, title=f"{name}: bound {bounds}"
    ).to_html(include_plotlyjs=plotlyjs if isinstance(plotlyjs, str) else bool(plotlyjs))
    atomic_write_text(files[2], html)
    return files


# ---------------------------------------------------------------------- the stage
def build_context(cfg: DictConfig, network: Any, env: Any, robot: Any) -> Any:
    """Wire the planner, optimiser, validity rule and validation settings."""
    from hydra.utils import instantiate

    from tdcr_mdn.planning import MixtureValidity
    from tdcr_mdn.planning.pipeline import PlanContext, ValidationSettings
    from tdcr_mdn.sim.hysteresis import HysteresisConfig

    if cfg.model.fast:
        from tdcr_mdn.models.fast import FusedMDN

        fused = FusedMDN(network)

        def predict(d: np.ndarray) -> Any:
            return fused.mixture(np.atleast_2d(d))
    else:
        predict = network.predict
    lower, upper = (np.asarray(x, dtype=np.float64) for x in robot.displacement_limits)
    validity = MixtureValidity(
        predict,
        env,
        clearance=float(cfg.planner.validity.clearance),
        resolution=float(cfg.planner.validity.resolution),
    )
    return PlanContext(
        env=env,
        predict=predict,
        validity=validity,
        lower=lower,
        upper=upper,
        plan=instantiate(cfg.planner.prm),
        optimize=instantiate(cfg.planner.optimizer),
        robot=robot,
        hysteresis=HysteresisConfig.from_config(_plain(cfg.uncertainty)),
        validation=ValidationSettings.from_mapping(_plain(cfg.validation)),
        optimizer_seed=int(cfg.planner.optimizer.get("seed", 0)),
    )


def make_tasks(cfg: DictConfig, ctx: Any, robot: Any) -> list[Any]:
    """The task set: ``tasks.file`` (checked) or seeded generation."""
    from tdcr_mdn.planning.tasks import check_tasks, generate_tasks, load_tasks
    from tdcr_mdn.planning.validation import body_collisions, body_edges

    if cfg.tasks.file is not None:
        tasks = load_tasks(cfg.tasks.file, robot.n_tendons)
        check_tasks(
            tasks, ctx.validity, ctx.lower, ctx.upper, source=f"tasks file {cfg.tasks.file}"
        )
        return tasks

    feasible = None
    if cfg.tasks.require_feasible or cfg.tasks.require_free_body:
        edges = body_edges(robot.body_faces())

        def feasible(d: np.ndarray) -> np.ndarray:
            sol = robot.solve_displacements(d)
            ok = sol.converged.detach().cpu().numpy().astype(bool)
            if cfg.tasks.require_feasible:
                ok &= sol.within_limits.detach().cpu().numpy().astype(bool)
            if cfg.tasks.require_free_body:
                ok &= ~body_collisions(ctx.env, robot.body_vertices(sol), edges)
            return ok

    return generate_tasks(
        ctx.validity,
        ctx.lower,
        ctx.upper,
        n_tasks=int(cfg.tasks.n_tasks),
        seed=int(cfg.tasks.seed),
        feasible=feasible,
        min_separation=float(cfg.tasks.min_separation),
    )


def _run_tasks(
    cfg: DictConfig,
    ctx: Any,
    robot: Any,
    tasks: list[Any],
    keys: list[str],
    client: Any,
    experiment_id: str | None,
    parent_id: str | None,
) -> tuple[list[dict[str, Any]], int]:
    """Run (or reuse from the cache) every task; figures, records, child runs."""
    from tdcr_mdn.io import atomic_write_json
    from tdcr_mdn.planning.pipeline import run_task

    out_dir = Path(cfg.outputs.dir)
    cache_dir = Path(cfg.outputs.cache)
    records: list[dict[str, Any]] = []
    skipped = 0
    for index, (task, key) in enumerate(zip(tasks, keys, strict=True)):
        cache_file = cache_dir / f"{task.name}-{key}.json"
        fresh = cfg.force or not cache_file.is_file()
        if fresh:
            record = run_task(task, ctx, index=index)
            record["key"] = key
            atomic_write_json(cache_file, record)
        else:
            record = json.loads(cache_file.read_text(encoding="utf-8"))
            skipped += 1
            log.info("task %s (key %s) already finished: skipping", task.name, key)
        files: list[Path] = []
        if record["solved"] and cfg.figures.enabled:
            files = [out_dir / f"{task.name}_{s}" for s in ("bound.png", "scene.png", "scene.html")]
            if fresh or not all(f.is_file() for f in files):
                files = _task_figures(cfg, ctx, robot, record, out_dir)
        atomic_write_json(out_dir / "tasks" / f"{task.name}.json", record)
        if client is not None:
            _log_child(client, experiment_id, parent_id, key, record, files)
        records.append(record)

    return records, skipped


def run(cfg: DictConfig) -> dict[str, Any]:
    """Plan every task of the set; write the reports and the MLflow runs; return the summary."""
    with torch_threads(cfg.get("threads")):
        return _run(cfg)


def _run(cfg: DictConfig) -> dict[str, Any]:
    import matplotlib.pyplot as plt
    from hydra.utils import instantiate

    from tdcr_mdn.io import atomic_savefig, atomic_write_json
    from tdcr_mdn.planning.figures import summary_figure
    from tdcr_mdn.planning.pipeline import summarize
    from tdcr_mdn.robot import TendonRobot

    t0 = time.perf_counter()
    robot_config = _plain(cfg.robot)
    robot = TendonRobot.from_config(cfg.robot)
    network, uri = load_model(cfg, robot_config, robot.n_tendons)
    env = instantiate(cfg.env, _convert_="all")
    ctx = build_context(cfg, network, env, robot)
    tasks = make_tasks(cfg, ctx, robot)
    log.info("%d tasks in %s (%s), model %s", len(tasks), env.name, env, uri)

    common = {
        "version": CACHE_VERSION,
        "model": network_sha256(network),
        "env": environment_sha256(env),
        "robot": robot_config,
        "uncertainty": _plain(cfg.uncertainty),
        "planner": _plain(cfg.planner),
        "validation": _plain(cfg.validation),
    }
    common_key = _sha(common)[:16]
    keys = [_sha({"common": common_key, "task": t.to_dict()})[:16] for t in tasks]
    plan_key = _sha({"common": common_key, "tasks": keys})[:16]
    out_dir = Path(cfg.outputs.dir)
    atomic_write_json(
        out_dir / "tasks.json", {"env": env.name, "tasks": [t.to_dict() for t in tasks]}
    )

    client = parent_id = experiment_id = None
    if cfg.tracking.enabled:
        client = _tracking_client(cfg)
        experiment_id = client.get_experiment_by_name(cfg.tracking.experiment).experiment_id
        found = _find_run(client, experiment_id, {TAG_PLAN_KEY: plan_key})
        if found is None:
            parent_id = client.create_run(
                experiment_id,
                run_name=f"plan-{env.name}",
                tags={TAG_STAGE: "plan", TAG_PLAN_KEY: plan_key, TAG_MODEL_URI: uri},
            ).info.run_id
            from tdcr_mdn.training.sweep import flatten

            params = flatten(
                {
                    "env": _plain(cfg.env),
                    "planner": _plain(cfg.planner),
                    "tasks": _plain(cfg.tasks),
                    "validation": _plain(cfg.validation),
                    "model": {"uri": uri, "sha256": common["model"]},
                    "uncertainty": {"name": cfg.uncertainty.name},
                }
            )
            from mlflow.entities import Param

            items = [Param(k, str(v)[:6000]) for k, v in params.items()]
            for i in range(0, len(items), 100):
                client.log_batch(parent_id, params=items[i : i + 100])
        else:
            parent_id = found.info.run_id
            client.update_run(parent_id, status="RUNNING")

    try:
        records, skipped = _run_tasks(
            cfg, ctx, robot, tasks, keys, client, experiment_id, parent_id
        )
    except BaseException:
        if client is not None:
            client.set_terminated(parent_id, "FAILED")
        raise
    summary = summarize(records)
    summary.update(
        {
            "env": env.name,
            "env_triangles": env.n_triangles,
            "model_uri": uri,
            "n_components": network.n_components,
            "skipped_finished": skipped,
            "plan_key": plan_key,
            "wall_s": time.perf_counter() - t0,
        }
    )
    atomic_write_json(Path(cfg.outputs.metrics), summary)
    figure = out_dir / "summary.png"
    if cfg.figures.enabled and summary["tasks_solved"]:
        fig = summary_figure(records)
        atomic_savefig(fig, figure, dpi=120)
        plt.close(fig)
    if client is not None:
        _log_metrics(
            client,
            parent_id,
            _metrics(
                "plan", {k: v for k, v in summary.items() if isinstance(v, Mapping | int | float)}
            ),
        )
        client.log_dict(parent_id, summary, "plan.json")
        client.log_artifact(parent_id, str(out_dir / "tasks.json"))
        if figure.is_file():
            client.log_artifact(parent_id, str(figure), "figures")
        client.set_terminated(parent_id, "FINISHED")
        summary["mlflow_parent_run_id"] = parent_id
    log.info(
        "plan %s: %d/%d solved, bound mean %s -> BO %s / random %s",
        env.name,
        summary["tasks_solved"],
        summary["n_tasks"],
        summary["bound"]["initial"]["mean"],
        summary["bound"]["bo"]["mean"],
        summary["bound"]["random"]["mean"],
    )
    return summary


@hydra.main(config_path=str(CONF_DIR), config_name="plan", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
