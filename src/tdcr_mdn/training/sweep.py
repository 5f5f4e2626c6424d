"""Sweep bookkeeping: idempotent jobs, MLflow parent/child runs, the sweep summary.

Every job is keyed by its parameters (the resolved training config without paths,
tracking and logging, plus the sha256 of the data arrays). Its folder
``<models_dir>/<sweep_name>/<job>/`` holds ``state.json`` (key, MLflow run), the
Lightning checkpoints ``best.ckpt``/``last.ckpt``, and ``result.json`` once finished.
Re-running a job with the same key skips it when finished and resumes it from
``last.ckpt`` in the same MLflow run otherwise, so an interrupted Hydra multirun is
finished by simply running the same command again.

A multirun (any ``-m``) is one MLflow parent run keyed by the command line (its
overrides and the sweeper's parameters) with one child per job. ``SweepCallback``
(a Hydra callback, see ``conf/train.yaml``) opens the parent before the jobs start and
writes the summary when they have finished: ``reports/sweep.json``, the NLL-vs-K plot
data (DVC plots format) and figure, the mode-collapse summary, the selected model
(lowest validation NLL among models without collapse, ties to fewer components; test
NLL reported beside, never used to choose) registered in the MLflow model registry.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import io
import json
import logging
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.io import atomic_savefig, atomic_write_json, atomic_write_text

log = logging.getLogger(__name__)

PARENT_ENV = "TDCR_SWEEP_PARENT"
TAG_PARENT_KEY = "tdcr.parent_key"
TAG_JOB_KEY = "tdcr.job_key"
TAG_STATUS = "tdcr.status"
TAG_REGISTERED = "tdcr.registered"
MLFLOW_PARENT_TAG = "mlflow.parentRunId"
MLFLOW_RUN_NAME = "mlflow.runName"
# config keys that never change what a job computes
NON_JOB_KEYS = (
    "paths",
    "tracking",
    "hydra",
    "logger",
    "outputs",
    "registry",
    "selection",
    "threads",
    "force",
    "sweep_name",
)


def _sha(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def flatten(obj: Any, prefix: str = "") -> dict[str, str]:
    """Nested dicts/lists -> ``{"a.b.0": "value"}`` (MLflow params)."""
    out: dict[str, str] = {}
    if isinstance(obj, Mapping):
        for key, value in obj.items():
            out.update(flatten(value, f"{prefix}{key}."))
    elif isinstance(obj, list | tuple) and obj and any(isinstance(v, Mapping) for v in obj):
        for i, value in enumerate(obj):
            out.update(flatten(value, f"{prefix}{i}."))
    else:
        out[prefix.rstrip(".")] = json.dumps(obj) if isinstance(obj, list | tuple) else str(obj)
    return out


# ---------------------------------------------------------------------- the parent run
@dataclass
class ParentRun:
    """One multirun: its key, MLflow run (None without tracking) and swept config keys."""

    key: str
    sweep_name: str
    swept_keys: list[str] = field(default_factory=list)
    overrides: list[str] = field(default_factory=list)
    run_id: str | None = None

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ParentRun:
        return cls(**json.loads(text))


def swept_keys_of(overrides: Sequence[str], sweeper_params: Mapping[str, Any] | None) -> list[str]:
    """Config keys a multirun varies: sweep overrides on the command line + sweeper params."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(overrides))
    keys = [o.key_or_group for o in parsed if o.is_sweep_override()]
    for key in sweeper_params or {}:
        key = str(key).lstrip("+~")
        if key not in keys:
            keys.append(key)
    return keys


def mlflow_client(cfg: DictConfig) -> Any:
    """Point MLflow at the configured store (``tracking.setup_mlflow``); return a client."""
    from mlflow.tracking import MlflowClient

    from tdcr_mdn.tracking.runs import setup_mlflow

    setup_mlflow(cfg.tracking.uri, cfg.tracking.experiment, cfg.tracking.artifact_location)
    return MlflowClient()


def _experiment_id(client: Any, cfg: DictConfig) -> str:
    return client.get_experiment_by_name(cfg.tracking.experiment).experiment_id


def _find_runs(client: Any, experiment_id: str, tags: Mapping[str, str]) -> list[Any]:
    filters = " and ".join(f"tags.`{k}` = '{v}'" for k, v in tags.items())
    return client.search_runs(
        [experiment_id], filter_string=filters, order_by=["attributes.start_time DESC"]
    )


def start_parent(
    cfg: DictConfig, overrides: Sequence[str], sweeper_params: Mapping[str, Any] | None = None
) -> ParentRun:
    """Find or create the parent run of a multirun (same command line -> same parent)."""
    overrides = [str(o) for o in overrides]
    swept = swept_keys_of(overrides, sweeper_params)
    sweep_name = str(cfg.sweep_name)
    key = _sha(
        {
            "sweep_name": sweep_name,
            "overrides": sorted(overrides),
            "sweeper": {str(k): str(v) for k, v in (sweeper_params or {}).items()},
        }
    )[:16]
    parent = ParentRun(key=key, sweep_name=sweep_name, swept_keys=swept, overrides=overrides)
    if cfg.tracking.enabled:
        client = mlflow_client(cfg)
        exp = _experiment_id(client, cfg)
        found = _find_runs(client, exp, {TAG_PARENT_KEY: key})
        if found:
            parent.run_id = found[0].info.run_id
            client.update_run(parent.run_id, status="RUNNING")
        else:
            run = client.create_run(
                exp,
                run_name=sweep_name,
                tags={
                    TAG_PARENT_KEY: key,
                    "tdcr.stage": "train-sweep",
                    "tdcr.overrides": " ".join(overrides)[:5000],
                    "tdcr.swept_keys": ",".join(swept),
                },
            )
            parent.run_id = run.info.run_id
            client.log_param(parent.run_id, "sweep_name", sweep_name)
    log.info("sweep %s: parent key %s, MLflow run %s", sweep_name, key, parent.run_id)
    return parent


# ---------------------------------------------------------------------- job identity
def job_config(cfg: DictConfig) -> dict[str, Any]:
    """The part of the config that changes what a job computes (no paths, tracking, ...).

    These values are the job's MLflow params; everything else goes to ``config.yaml``.
    """
    container = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(container, dict)
    relevant = {k: v for k, v in container.items() if k not in NON_JOB_KEYS}
    datamodule = dict(relevant.get("datamodule") or {})
    datamodule.pop("data_dir", None)  # the data content is keyed by its hashes instead
    relevant["datamodule"] = datamodule
    return relevant


def job_key(cfg: DictConfig, data_hashes: Mapping[str, Any]) -> str:
    """Hash of everything that changes what a job computes (config + data content)."""
    return _sha({"config": job_config(cfg), "data": data_hashes})[:16]


def job_name(cfg: DictConfig, parent: ParentRun | None) -> str:
    """``kXX`` plus ``-<leaf>=<value>`` for every other swept key (``k03-depth=2``)."""
    name = f"k{int(cfg.model.n_components):02d}"
    for key in parent.swept_keys if parent else []:
        if key == "model.n_components":
            continue
        value = OmegaConf.select(cfg, key, default=None)
        leaf = key.rsplit(".", 1)[-1].replace("/", "_")
        text = str(value).replace("/", "_").replace(" ", "")
        name += f"-{leaf}={text}"
    return name


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """Exclusive advisory lock on ``path`` (parallel joblib workers share one store)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def find_or_create_child(
    client: Any,
    cfg: DictConfig,
    *,
    key: str,
    name: str,
    parent: ParentRun | None,
    lock_dir: Path,
) -> tuple[str, bool]:
    """The MLflow run of this job (same key under the same parent); ``(run_id, is_new)``."""
    exp = _experiment_id(client, cfg)
    tags = {TAG_JOB_KEY: key}
    if parent is not None and parent.run_id is not None:
        tags[MLFLOW_PARENT_TAG] = parent.run_id
    with file_lock(lock_dir / ".mlflow-runs.lock"):
        found = [
            r
            for r in _find_runs(client, exp, tags)
            if parent is not None or MLFLOW_PARENT_TAG not in r.data.tags
        ]
        if found:
            run_id = found[0].info.run_id
            client.update_run(run_id, status="RUNNING")
            return run_id, False
        run = client.create_run(
            exp, run_name=name, tags={**tags, "tdcr.stage": "train", TAG_STATUS: "running"}
        )
        return run.info.run_id, True


def log_params_once(client: Any, run_id: str, params: Mapping[str, str]) -> None:
    """Log only params the run does not have yet (a resumed run keeps its values)."""
    from mlflow.entities import Param

    have = client.get_run(run_id).data.params
    changed = [k for k, v in params.items() if k in have and have[k] != str(v)[:6000]]
    if changed:
        raise ValueError(
            f"MLflow run {run_id} already has different values for {changed[:5]}; "
            "a job's parameters define its key, so this run belongs to another job"
        )
    new = [Param(k, str(v)[:6000]) for k, v in params.items() if k not in have]
    for i in range(0, len(new), 100):
        client.log_batch(run_id, params=new[i : i + 100])


# ---------------------------------------------------------------------- the summary
def selected_job(rows: Sequence[Mapping[str, Any]], tie_tolerance: float) -> str | None:
    """Lowest validation NLL among models without collapse; within ``tie_tolerance`` nats
    of the best, the fewest components wins. Test NLL plays no part."""
    ok = [r for r in rows if not r["collapsed"]] or list(rows)
    if not ok:
        return None
    best = min(r["val_nll"] for r in ok)
    close = [r for r in ok if r["val_nll"] <= best + tie_tolerance]
    return min(close, key=lambda r: (r["n_components"], r["val_nll"]))["job"]


def collect_results(models_dir: Path, parent_key: str) -> list[dict[str, Any]]:
    """``result.json`` of every finished job of this parent, sorted by K then name."""
    rows = []
    for file in sorted(models_dir.glob("*/result.json")):
        result = json.loads(file.read_text(encoding="utf-8"))
        if result.get("parent_key") == parent_key:
            rows.append(result)
    return sorted(rows, key=lambda r: (r["n_components"], r["job"]))


def summarize(cfg: DictConfig, parent: ParentRun) -> dict[str, Any]:
    """Write the sweep summary files and log them (and the selected model) to the parent."""
    from tdcr_mdn.models.figures import nll_vs_k_figure

    models_dir = Path(cfg.paths.models_dir) / parent.sweep_name
    results = collect_results(models_dir, parent.key)
    if not results:
        raise RuntimeError(
            f"sweep {parent.sweep_name}: no finished job found under {models_dir} "
            f"for parent key {parent.key}"
        )
    rows = [
        {
            "job": r["job"],
            "n_components": r["n_components"],
            "val_nll": r["metrics"]["best/val/nll"],
            "test_nll": r["metrics"]["test/nll"],
            "collapsed": r["collapsed"],
            "epochs": r["epochs"],
            "best_epoch": r["best_epoch"],
            "mode": {
                k.removeprefix("test/mode/"): v
                for k, v in r["metrics"].items()
                if k.startswith("test/mode/") and "weight_k" not in k
            },
            "val_mode": {
                k.removeprefix("best/val/mode/"): v
                for k, v in r["metrics"].items()
                if k.startswith("best/val/mode/") and "weight_k" not in k
            },
            "mean_weights": [
                v for k, v in sorted(r["metrics"].items()) if k.startswith("test/mode/weight_k")
            ],
            "model_dir": r["model_dir"],
            "run_id": r.get("run_id"),
        }
        for r in results
    ]
    chosen = selected_job(rows, float(cfg.selection.tie_tolerance))
    for row in rows:
        row["selected"] = row["job"] == chosen
    selected = next(r for r in rows if r["selected"])
    summary = {
        "sweep": parent.sweep_name,
        "parent_key": parent.key,
        "parent_run_id": parent.run_id,
        "selection": {
            "rule": "lowest val NLL among models without collapse (no component with "
            f"mean val weight < {cfg.model.dead_weight}); within {cfg.selection.tie_tolerance} "
            "nats of the best the fewest components wins; test NLL is not used",
            "job": chosen,
            "n_components": selected["n_components"],
            "val_nll": selected["val_nll"],
            "test_nll": selected["test_nll"],
        },
        "units": "mean negative log-likelihood per point, nats, coordinates in metres",
        "jobs": {r["job"]: {k: v for k, v in r.items() if k != "job"} for r in rows},
    }
    out = cfg.outputs
    atomic_write_json(out.sweep_json, summary)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["n_components", "job", "val_nll", "test_nll", "effective_k", "collapsed"])
    for r in rows:
        writer.writerow(
            [
                r["n_components"],
                r["job"],
                f"{r['val_nll']:.6f}",
                f"{r['test_nll']:.6f}",
                f"{r['mode'].get('effective_k', float('nan')):.4f}",
                int(r["collapsed"]),
            ]
        )
    atomic_write_text(out.nll_plot, buf.getvalue())
    figure_path = Path(out.figures_dir) / f"{parent.sweep_name}_nll_vs_k.png"
    atomic_savefig(nll_vs_k_figure(rows), figure_path, dpi=120)
    summary["files"] = {
        "sweep_json": str(out.sweep_json),
        "nll_plot": str(out.nll_plot),
        "figure": str(figure_path),
    }
    if cfg.tracking.enabled and parent.run_id is not None:
        summary["registered"] = _log_parent(cfg, parent, rows, selected, summary, figure_path)
    log.info(
        "sweep %s: selected %s (K=%d, val NLL %.4f, test NLL %.4f)",
        parent.sweep_name,
        chosen,
        selected["n_components"],
        selected["val_nll"],
        selected["test_nll"],
    )
    return summary


def _log_parent(
    cfg: DictConfig,
    parent: ParentRun,
    rows: Sequence[Mapping[str, Any]],
    selected: Mapping[str, Any],
    summary: Mapping[str, Any],
    figure_path: Path,
) -> dict[str, Any] | None:
    import mlflow
    from mlflow.entities import Metric

    from tdcr_mdn.models.network import MixtureDensityNetwork
    from tdcr_mdn.tracking.registry import log_network

    client = mlflow_client(cfg)
    run_id = parent.run_id
    assert run_id is not None
    metrics = []
    for r in rows:
        k = int(r["n_components"])
        for name, value in (
            ("sweep/val_nll", r["val_nll"]),
            ("sweep/test_nll", r["test_nll"]),
            ("sweep/effective_k", r["mode"].get("effective_k")),
            ("sweep/min_weight", r["mode"].get("min_weight")),
            ("sweep/dead_fraction", r["mode"].get("dead_fraction")),
            ("sweep/collapsed", float(r["collapsed"])),
        ):
            if value is not None:
                metrics.append(Metric(name, float(value), 0, k))
    metrics += [
        Metric("sweep/selected_k", float(selected["n_components"]), 0, 0),
        Metric("sweep/selected_val_nll", float(selected["val_nll"]), 0, 0),
        Metric("sweep/selected_test_nll", float(selected["test_nll"]), 0, 0),
    ]
    client.log_batch(run_id, metrics=metrics)
    client.set_tag(run_id, "tdcr.selected_job", selected["job"])
    client.log_dict(run_id, dict(summary), "sweep.json")
    client.log_artifact(run_id, str(figure_path), "figures")
    table = {
        "n_components": [r["n_components"] for r in rows],
        "job": [r["job"] for r in rows],
        "val_nll": [r["val_nll"] for r in rows],
        "test_nll": [r["test_nll"] for r in rows],
        "effective_k": [r["mode"].get("effective_k") for r in rows],
        "min_weight": [r["mode"].get("min_weight") for r in rows],
        "dead_fraction": [r["mode"].get("dead_fraction") for r in rows],
        "collapsed": [bool(r["collapsed"]) for r in rows],
        "selected": [bool(r["selected"]) for r in rows],
    }
    client.log_dict(run_id, table, "nll_vs_k_table.json")

    registered = None
    if cfg.registry.enabled:
        marker = f"{selected['job']}:{_sha(selected['model_dir'])[:8]}"
        previous = client.get_run(run_id).data.tags.get(TAG_REGISTERED, "")
        if previous.startswith(marker + "@"):
            registered = {"name": cfg.registry.name, "version": previous.rsplit("@", 1)[1]}
        else:
            network = MixtureDensityNetwork.load(Path(selected["model_dir"]) / "mdn.pt")
            info = log_network(
                network, name="model", registered_model_name=cfg.registry.name, run_id=run_id
            )
            version = str(info.registered_model_version)
            client.set_tag(run_id, TAG_REGISTERED, f"{marker}@{version}")
            mv = client.get_model_version(cfg.registry.name, version)
            client.set_model_version_tag(
                cfg.registry.name, version, "n_components", str(selected["n_components"])
            )
            client.set_model_version_tag(
                cfg.registry.name, version, "val_nll", f"{selected['val_nll']:.6f}"
            )
            registered = {"name": cfg.registry.name, "version": str(mv.version)}
    client.set_terminated(run_id, "FINISHED")
    if mlflow.active_run() is not None and mlflow.active_run().info.run_id == run_id:
        mlflow.end_run()
    return registered


# ---------------------------------------------------------------------- Hydra callback
try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra is a dependency
    _HydraCallback = object  # type: ignore[misc,assignment]


class SweepCallback(_HydraCallback):
    """Opens the MLflow parent before a multirun's jobs and summarises after them.

    The parent travels to the jobs (also in joblib worker processes, which inherit the
    environment) through the ``TDCR_SWEEP_PARENT`` environment variable.
    """

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        overrides = list(OmegaConf.select(config, "hydra.overrides.task", default=[]) or [])
        params = OmegaConf.select(config, "hydra.sweeper.params", default=None)
        params = OmegaConf.to_container(params) if params is not None else None
        parent = start_parent(config, overrides, params)
        os.environ[PARENT_ENV] = parent.to_json()

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        text = os.environ.pop(PARENT_ENV, None)
        if text is None:
            return
        summarize(config, ParentRun.from_json(text))
