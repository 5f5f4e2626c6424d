"""``tdcr-evaluate``: evaluate a trained MDN on a split; one MLflow run per evaluation.

    tdcr-evaluate                                   # the sweep's selected model, data/default/test
    tdcr-evaluate model.uri=models:/tdcr-mdn/3 data=paper
    tdcr-evaluate model.uri=models/n_components/k03/mdn.pt split_path=data/lab/test
    tdcr-evaluate -m model.k=range(1,11)            # every K of the sweep

The metrics are computed by ``tdcr_mdn.evaluation.pipeline.evaluate_model``. This module
finds the model (``reports/sweep.json`` or ``model.uri``) and its MLflow runs, loads the
split, and writes ``reports/<name>.json`` (DVC metrics), ``reports/plots/<name>_*.csv``
(DVC plots), ``reports/<name>/{tables,figures}/`` and the MLflow run: metrics ``eval/...``,
the HDR coverage curve as ``eval/hdr_coverage`` (step = level in percent), the per-K table
as ``eval/sweep/*`` (step = K), tables and figures as artifacts, tags linking the model.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.cli import CONF_DIR

log = logging.getLogger(__name__)

TAG_STAGE = "tdcr.stage"
TAG_MODEL_URI = "tdcr.model_uri"
TAG_MODEL_RUN = "tdcr.model_run_id"
TAG_SWEEP_PARENT = "tdcr.sweep_parent_run_id"
TAG_MODEL_JOB = "tdcr.model_job"
TAG_DATA = "tdcr.data"
TAG_DATA_SHA = "tdcr.data_sha256"
_MLFLOW_SCHEMES = ("models:/", "runs:/", "mlflow-artifacts:/")
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass
class ModelSource:
    """The evaluated network and where it came from (uri, sweep job, MLflow runs)."""

    network: Any
    uri: str
    job: str | None
    run_id: str | None
    parent_run_id: str | None


def _read_json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def _client(cfg: DictConfig) -> Any:
    from mlflow.tracking import MlflowClient

    from tdcr_mdn.tracking.runs import setup_mlflow

    setup_mlflow(cfg.tracking.uri, cfg.tracking.experiment, cfg.tracking.artifact_location)
    return MlflowClient()


def _load_network(uri: str) -> Any:

    try:
        from tdcr_mdn.tracking.registry import load_network

        return load_network(uri)
    except FileNotFoundError as err:
        raise FileNotFoundError(f"model.uri={uri!r}: {err}") from None
    except ValueError as err:
        raise ValueError(f"model.uri={uri!r}: cannot load a model ({err})") from None


def _sweep_job(summary: dict[str, Any], k: int | None, path: Path) -> str:
    jobs = summary.get("jobs") or {}
    if k is None:
        job = (summary.get("selection") or {}).get("job")
        if job not in jobs:
            raise ValueError(f"{path}: the sweep summary names no selected job")
        return str(job)
    matches = sorted(j for j, row in jobs.items() if int(row["n_components"]) == int(k))
    if not matches:
        have = sorted({int(row["n_components"]) for row in jobs.values()})
        raise ValueError(f"model.k={k}: the sweep in {path} has no job with K={k}; it has K={have}")
    selected = [j for j in matches if jobs[j].get("selected")]
    return (selected or matches)[0]


def _job_file(row: dict[str, Any]) -> Path:
    return Path(str(row["model_dir"])) / "mdn.pt"


def _runs_of_file(path: Path, summary: dict[str, Any] | None) -> tuple[str | None, str | None]:
    """``(model run id, sweep parent run id)`` of a checkpoint inside a job folder."""
    job_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
    state = _read_json(job_dir / "result.json") or _read_json(job_dir / "state.json") or {}
    run_id = state.get("run_id")
    parent = None
    if summary is not None and state.get("parent_key") == summary.get("parent_key"):
        parent = summary.get("parent_run_id")
    return run_id, parent


def _runs_of_uri(client: Any, uri: str) -> tuple[str | None, str | None]:
    """``(model run id, sweep parent run id)`` of a ``models:/`` or ``runs:/`` URI.

    A registered model is logged in the sweep's parent run, which names the selected job
    (tag ``tdcr.selected_job``); the model's own run is that job's child run.
    """
    from tdcr_mdn.training.sweep import MLFLOW_PARENT_TAG

    run_id = None
    if uri.startswith("runs:/"):
        run_id = uri.removeprefix("runs:/").split("/", 1)[0]
    elif uri.startswith("models:/"):
        ref = uri.removeprefix("models:/")
        if "@" in ref:
            name, alias = ref.split("@", 1)
            run_id = client.get_model_version_by_alias(name, alias).run_id
        else:
            name, _, version = ref.partition("/")
            if version.isdigit():
                run_id = client.get_model_version(name, version).run_id
    if not run_id:
        return None, None
    run = client.get_run(run_id)
    tags = run.data.tags
    if MLFLOW_PARENT_TAG in tags:
        return run_id, tags[MLFLOW_PARENT_TAG]
    job = tags.get("tdcr.selected_job")
    if job:
        children = client.search_runs(
            [run.info.experiment_id],
            filter_string=f"tags.`{MLFLOW_PARENT_TAG}` = '{run_id}' and "
            f"tags.`mlflow.runName` = '{job}'",
        )
        return (children[0].info.run_id if children else None), run_id
    return run_id, None


def resolve_model(cfg: DictConfig, summary: dict[str, Any] | None) -> ModelSource:
    """The network to evaluate: ``model.uri``, else the sweep's job (``model.k`` or selected)."""
    uri = cfg.model.uri
    summary_path = Path(cfg.sweep_summary)
    if uri is None:
        if summary is None:
            raise FileNotFoundError(
                f"model.uri is null and there is no sweep summary at {summary_path}: run "
                "`tdcr-train -m sweep=n_components` first or pass model.uri=<checkpoint or "
                "MLflow URI>"
            )
        job = _sweep_job(summary, cfg.model.k, summary_path)
        row = summary["jobs"][job]
        file = _job_file(row)
        uri = str(file)
        if not file.is_file() and row.get("run_id") and cfg.tracking.enabled:
            uri = f"runs:/{row['run_id']}/checkpoints/mdn.pt"
        if uri.startswith(_MLFLOW_SCHEMES):
            _client(cfg)
        network = _load_network(uri)
        return ModelSource(network, uri, job, row.get("run_id"), summary.get("parent_run_id"))
    uri = str(uri)
    if cfg.model.k is not None:
        raise ValueError(
            f"model.k={cfg.model.k} and model.uri={uri!r}: give one of them "
            "(model.k picks a model of the sweep)"
        )
    if uri.startswith(_MLFLOW_SCHEMES):
        client = _client(cfg)
        network = _load_network(uri)
        run_id, parent = _runs_of_uri(client, uri)
        return ModelSource(network, uri, None, run_id, parent)
    network = _load_network(uri)
    run_id, parent = _runs_of_file(Path(uri), summary)
    if run_id is not None and parent is None and cfg.tracking.enabled:
        from tdcr_mdn.training.sweep import MLFLOW_PARENT_TAG

        try:
            parent = _client(cfg).get_run(run_id).data.tags.get(MLFLOW_PARENT_TAG)
        except Exception as err:  # a run id of another store: keep the link we have
            log.warning("model run %s not found in the tracking store (%s)", run_id, err)
    return ModelSource(network, uri, None, run_id, parent)


def sweep_models(
    cfg: DictConfig, summary: dict[str, Any] | None, split: Any, skipped: dict[str, str]
) -> list[Any]:
    """Every model of the sweep that fits the split (per-K table, K = 1 baseline)."""
    from tdcr_mdn.evaluation.pipeline import SweepModel, check_model_matches_data

    if not cfg.per_k:
        skipped["sweep"] = "disabled (per_k=false)"
        return []
    if summary is None:
        skipped["sweep"] = f"no sweep summary at {cfg.sweep_summary}"
        return []
    models = []
    for job, row in sorted((summary.get("jobs") or {}).items()):
        file = _job_file(row)
        uri = str(file)
        if not file.is_file():
            if not (row.get("run_id") and cfg.tracking.enabled):
                skipped[f"sweep/{job}"] = f"{file} does not exist"
                continue
            uri = f"runs:/{row['run_id']}/checkpoints/mdn.pt"
            _client(cfg)
        try:
            network = _load_network(uri)
            check_model_matches_data(network, split)
        except (OSError, ValueError) as err:
            skipped[f"sweep/{job}"] = str(err)
            continue
        models.append(SweepModel(job=job, network=network, record=row))
    return models


def _check_robot(cfg: DictConfig, network: Any) -> Any:
    """The baselines' robot: ``cfg.robot``, which must be the robot the model learned."""
    from tdcr_mdn.robot import TendonRobot

    if network.robot_config is not None:
        try:
            network.check_compatible(robot_config=cfg.robot, source="model")
        except ValueError as err:
            raise ValueError(
                f"robot={cfg.robot.get('name')!r}: the physics baselines need the robot the "
                f"model was trained for ({err}); choose that robot or set metrics.baselines=[]"
            ) from None
    return TendonRobot.from_config(cfg.robot)


def _output_name(cfg: DictConfig) -> str:
    name = cfg.outputs.name
    if name is None:
        name = "eval" if cfg.model.k is None else f"eval_k{int(cfg.model.k):02d}"
    name = str(name)
    if not _NAME.match(name):
        raise ValueError(f"outputs.name={name!r}: use letters, digits, '_', '-' and '.' only")
    return name


def _csv_text(rows: list[dict[str, Any]]) -> str:
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: "" if row.get(c) is None else row.get(c) for c in columns})
    return buf.getvalue()


def write_outputs(
    report: Any, headline: dict[str, Any], out_dir: Path, name: str
) -> dict[str, Path]:
    """Write ``<out_dir>/<name>.json``, the DVC plots files, tables and figures (atomic);
    return ``{label: path}``. The folder ``<out_dir>/<name>/`` is rewritten from scratch."""
    from tdcr_mdn.evaluation import save_figure
    from tdcr_mdn.io import atomic_write_json, atomic_write_text

    folder = out_dir / name
    if folder.is_dir():
        shutil.rmtree(folder)
    files: dict[str, Path] = {}
    for table, rows in report.tables().items():
        atomic_write_json(folder / "tables" / f"{table}.json", rows)
        atomic_write_text(folder / "tables" / f"{table}.csv", _csv_text(rows))
        files[f"table/{table}"] = folder / "tables" / f"{table}.json"
        files[f"table/{table}.csv"] = folder / "tables" / f"{table}.csv"
    for label, fig in report.figures().items():
        files[f"figure/{label}"] = save_figure(fig, folder / "figures" / f"{label}.png")
    plots = out_dir / "plots"
    reliability = [
        {"level": float(a), "coverage": float(c)}
        for a, c in zip(report.model.levels, report.model.coverage, strict=True)
    ]
    atomic_write_text(plots / f"{name}_reliability.csv", _csv_text(reliability))
    files["plot/reliability"] = plots / f"{name}_reliability.csv"
    atomic_write_text(plots / f"{name}_reliability_all.csv", _csv_text(report.reliability_table()))
    files["plot/reliability_all"] = plots / f"{name}_reliability_all.csv"
    if report.sweep:
        per_k = [
            {
                "n_components": r["n_components"],
                "job": r["job"],
                "nll": r["nll"],
                "calibration_error": r["calibration_error"],
                "effective_k": r["mode/effective_k"],
                "dead_fraction": r["mode/dead_fraction"],
            }
            for r in report.sweep
        ]
        atomic_write_text(plots / f"{name}_per_k.csv", _csv_text(per_k))
        files["plot/per_k"] = plots / f"{name}_per_k.csv"
    atomic_write_json(out_dir / f"{name}.json", headline)
    files["metrics"] = out_dir / f"{name}.json"
    return files


def _log_mlflow(
    cfg: DictConfig,
    report: Any,
    files: dict[str, Path],
    tags: dict[str, str],
    run_name: str,
) -> str:
    import mlflow
    from mlflow.entities import Metric

    from tdcr_mdn.training.sweep import flatten

    client = _client(cfg)
    exp = client.get_experiment_by_name(cfg.tracking.experiment).experiment_id
    run = client.create_run(exp, run_name=run_name, tags=tags)
    run_id = run.info.run_id
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    params = [mlflow.entities.Param(k, str(v)[:6000]) for k, v in flatten(resolved).items()]
    for i in range(0, len(params), 100):
        client.log_batch(run_id, params=params[i : i + 100])
    now = int(time.time() * 1000)
    metrics = [Metric(f"eval/{k}", float(v), now, 0) for k, v in report.metrics().items()]
    for a, c in zip(report.model.levels, report.model.coverage, strict=True):
        metrics.append(Metric("eval/hdr_coverage", float(c), now, round(100 * float(a))))
    for r in report.sweep:
        k = int(r["n_components"])
        for key in ("nll", "calibration_error", "mode/min_weight", "mode/effective_k"):
            metrics.append(Metric(f"eval/sweep/{key}", float(r[key]), now, k))
        metrics.append(Metric("eval/sweep/mode/dead_fraction", r["mode/dead_fraction"], now, k))
    for i in range(0, len(metrics), 500):
        client.log_batch(run_id, metrics=metrics[i : i + 500])
    for label, path in files.items():
        folder = label.split("/", 1)[0]
        client.log_artifact(run_id, str(path), {"table": "tables", "figure": "figures"}.get(folder))
    client.set_terminated(run_id, "FINISHED")
    return run_id


def run(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate one model (see the module docstring); return the headline dict."""
    import torch

    from tdcr_mdn.data import load_split
    from tdcr_mdn.evaluation.pipeline import EvaluationSettings, evaluate_model
    from tdcr_mdn.io import atomic_write_json, sha256_file

    started = time.perf_counter()
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    metrics_cfg = OmegaConf.to_container(cfg.metrics, resolve=True)
    assert isinstance(metrics_cfg, dict)
    settings = EvaluationSettings.from_mapping(metrics_cfg)
    name = _output_name(cfg)

    summary = _read_json(Path(cfg.sweep_summary))
    source = resolve_model(cfg, summary)
    data_dir = Path(cfg.paths.data_dir) / str(cfg.data.name)
    split_path = Path(cfg.split_path) if cfg.split_path else data_dir / str(cfg.split)
    split = load_split(split_path)
    train_path = Path(cfg.train_split_path) if cfg.train_split_path else data_dir / "train"
    skipped: dict[str, str] = {}
    train_split = None
    if settings.baselines:
        if (train_path / "meta.json").is_file():
            train_split = load_split(train_path)
        else:
            skipped["baselines"] = f"no training split at {train_path} to fit the tube radius"
    robot = _check_robot(cfg, source.network) if settings.baselines else None
    models = sweep_models(cfg, summary, split, skipped)
    bench = _read_json(Path(cfg.bench_report))
    timing = None
    if bench is not None:
        timing = list(bench.get("records", []))
    else:
        skipped["bench"] = f"no {cfg.bench_report}: timing is an inline latency measurement"

    report = evaluate_model(
        source.network,
        split,
        settings=settings,
        train_split=train_split,
        robot=robot,
        sweep_models=models,
        timing=timing,
        oracle=bool(cfg.oracle),
        dead_weight=float(cfg.dead_weight),
    )
    report.skipped.update(skipped)
    for what, why in sorted(report.skipped.items()):
        log.info("skipped %s: %s", what, why)

    data_sha = sha256_file(split_path / "meta.json")
    headline = report.headline()
    headline["model"] = {
        "uri": source.uri,
        "job": source.job,
        "run_id": source.run_id,
        "sweep_parent_run_id": source.parent_run_id,
    }
    headline["data"] = {
        "split": str(split_path),
        "source": split.meta.get("source"),
        "meta_sha256": data_sha,
    }
    headline["oracle_subsample"] = (
        f"at most {settings.oracle_points} points per configuration (seeded, seed "
        f"{settings.seed}) in the oracle fits and the gap"
    )
    run_id = None
    tags = {
        TAG_STAGE: "evaluate",
        TAG_MODEL_URI: source.uri,
        TAG_MODEL_RUN: source.run_id or "",
        TAG_SWEEP_PARENT: source.parent_run_id or "",
        TAG_MODEL_JOB: source.job or "",
        TAG_DATA: str(split_path),
        TAG_DATA_SHA: data_sha,
    }
    headline["seconds"] = time.perf_counter() - started  # the metrics, without figures
    files = write_outputs(report, headline, Path(cfg.outputs.dir), name)
    if cfg.tracking.enabled:
        run_id = _log_mlflow(cfg, report, files, tags, run_name=f"evaluate-{name}")
        # the local metrics file also names the run (the logged copy predates the id)
        headline["evaluation_run_id"] = run_id
    headline["seconds_total"] = time.perf_counter() - started
    atomic_write_json(files["metrics"], headline)
    log.info(
        "evaluated %s (K=%d) on %s: NLL %.3f nats/point, calibration error %.3f%s in %.0f s",
        source.uri,
        report.n_components,
        split_path,
        headline["nll"],
        headline["calibration_error"],
        f", oracle gap {headline['oracle_gap_cross_fitted']:.3f} (cross-fitted)"
        if "oracle_gap_cross_fitted" in headline
        else "",
        headline["seconds"],
    )
    return {**headline, "files": {k: str(v) for k, v in files.items()}, "run_id": run_id}


@hydra.main(config_path=str(CONF_DIR), config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Console script ``tdcr-evaluate``."""
    result = run(cfg)
    print(
        f"tdcr-evaluate: K={result['n_components']} NLL {result['nll']:.3f} nats/point, "
        f"calibration error {result['calibration_error']:.3f}; {result['files']['metrics']}"
    )


if __name__ == "__main__":
    main()
