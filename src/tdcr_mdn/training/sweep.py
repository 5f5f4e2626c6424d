"""A multirun of the train stage: its MLflow parent and its summary.

A multirun (any ``-m``) is one MLflow parent run keyed by its command line (the overrides
and the sweeper's parameters) with one child per job (:mod:`tdcr_mdn.training.job`).
:func:`start_parent` opens the parent before the jobs start; :func:`summarize` writes the
summary when they have finished: ``paths.sweep_summary`` (a :class:`SweepSummary`, DVC
metrics), the NLL-vs-K plot data (DVC plots format) and figure, and logs them to the parent
with the selected model (lowest validation NLL among models without collapse, ties to fewer
components; the test NLL is reported beside it, never used to choose), which it registers in
the MLflow model registry. ``tdcr_mdn.training.callback.SweepCallback`` calls both.
"""

from __future__ import annotations

import csv
import io
import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig

from tdcr_mdn.config import path_name
from tdcr_mdn.io import atomic_savefig, atomic_write_text, sha256_json
from tdcr_mdn.models.figures import nll_vs_k_figure
from tdcr_mdn.plotting import replace_figures
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.artifacts import JobResult, SweepJob, SweepSummary
from tdcr_mdn.tracking.registry import load_network, register_network
from tdcr_mdn.tracking.runs import Tracker

log = logging.getLogger(__name__)

MODE_STATISTICS = ("effective_k", "min_weight", "dead_fraction")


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
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    keys = [o.key_or_group for o in parsed if o.is_sweep_override()]
    for key in sweeper_params or {}:
        key = str(key).lstrip("+~")
        if key not in keys:
            keys.append(key)
    return keys


def start_parent(
    cfg: DictConfig,
    overrides: Sequence[str],
    sweeper_params: Mapping[str, Any] | None = None,
    tracker: Tracker | None = None,
) -> ParentRun:
    """Find or create the parent run of a multirun (same command line -> same parent).

    ``tracker`` defaults to the one of ``cfg.tracking`` (none when tracking is off).
    """
    overrides = [str(o) for o in overrides]
    swept = swept_keys_of(overrides, sweeper_params)
    sweep_name = path_name("sweep_name", str(cfg.sweep_name))
    key = sha256_json(
        {
            "sweep_name": sweep_name,
            "overrides": sorted(overrides),
            "sweeper": {str(k): str(v) for k, v in (sweeper_params or {}).items()},
        }
    )[:16]
    parent = ParentRun(key=key, sweep_name=sweep_name, swept_keys=swept, overrides=overrides)
    tracker = tracker if tracker is not None else Tracker.from_config(cfg.tracking)
    if tracker is not None:
        parent.run_id, created = tracker.find_or_create(
            sweep_name,
            {T.PARENT_KEY: key},
            tags={
                T.STAGE: "train-sweep",
                T.OVERRIDES: " ".join(overrides),
                T.SWEPT_KEYS: ",".join(swept),
            },
        )
        if created:
            tracker.log_params(parent.run_id, {"sweep_name": sweep_name})
    log.info("sweep %s: parent key %s, MLflow run %s", sweep_name, key, parent.run_id)
    return parent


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


def collect_results(models_dir: Path, parent_key: str) -> list[JobResult]:
    """``result.json`` of every finished job of this parent, sorted by K then name."""
    results = [JobResult.read(file) for file in sorted(models_dir.glob("*/result.json"))]
    mine = [r for r in results if r is not None and r.parent_key == parent_key]
    return sorted(mine, key=lambda r: (r.n_components, r.job))


def _mode(metrics: Mapping[str, float], prefix: str) -> dict[str, float]:
    return {
        k.removeprefix(prefix): v
        for k, v in metrics.items()
        if k.startswith(prefix) and "weight_k" not in k
    }


def sweep_job(result: JobResult) -> SweepJob:
    """The summary's row of a finished job."""
    m = result.metrics
    return SweepJob(
        n_components=result.n_components,
        val_nll=m["best/val/nll"],
        test_nll=m["test/nll"],
        collapsed=result.collapsed,
        epochs=result.epochs,
        best_epoch=result.best_epoch,
        mode=_mode(m, "test/mode/"),
        val_mode=_mode(m, "best/val/mode/"),
        mean_weights=[v for k, v in sorted(m.items()) if k.startswith("test/mode/weight_k")],
        model_dir=result.model_dir,
        run_id=result.run_id,
        key=result.key,
    )


def build_summary(
    parent: ParentRun, results: Sequence[JobResult], *, tie_tolerance: float, dead_weight: float
) -> SweepSummary:
    """The sweep summary of finished ``results``, with the selected job marked."""
    jobs = {r.job: sweep_job(r) for r in results}
    rows = [{"job": name, **asdict(job)} for name, job in jobs.items()]
    chosen = selected_job(rows, tie_tolerance)
    for name, job in jobs.items():
        job.selected = name == chosen
    selected = jobs[chosen]  # type: ignore[index]
    return SweepSummary(
        sweep=parent.sweep_name,
        parent_key=parent.key,
        parent_run_id=parent.run_id,
        selection={
            "rule": "lowest val NLL among models without collapse (no component with "
            f"mean val weight < {dead_weight}); within {tie_tolerance} nats of the best the "
            "fewest components wins; test NLL is not used",
            "job": chosen,
            "n_components": selected.n_components,
            "val_nll": selected.val_nll,
            "test_nll": selected.test_nll,
            "dead_weight": dead_weight,
        },
        jobs=jobs,
    )


def nll_plot_csv(summary: SweepSummary) -> str:
    """The NLL-vs-K table in DVC's plots format (one row per job, by K)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["n_components", "job", "val_nll", "test_nll", "effective_k", "collapsed"])
    for name, job in summary.jobs.items():
        effective_k = job.mode.get("effective_k", float("nan"))
        writer.writerow(
            [
                job.n_components,
                name,
                f"{job.val_nll:.6f}",
                f"{job.test_nll:.6f}",
                f"{effective_k:.4f}",
                int(job.collapsed),
            ]
        )
    return buf.getvalue()


def summarize(cfg: DictConfig, parent: ParentRun, tracker: Tracker | None = None) -> dict[str, Any]:
    """Write the sweep summary files and log them (and the selected model) to the parent.

    Returns the summary as a dict, with ``files`` (what was written) and ``registered``
    (the registry version, when tracking and the registry are on).
    """
    models_dir = Path(cfg.paths.models_dir) / parent.sweep_name
    results = collect_results(models_dir, parent.key)
    if not results:
        raise RuntimeError(
            f"sweep {parent.sweep_name}: no finished job found under {models_dir} "
            f"for parent key {parent.key}"
        )
    summary = build_summary(
        parent,
        results,
        tie_tolerance=float(cfg.selection.tie_tolerance),
        dead_weight=float(cfg.model.dead_weight),
    )
    summary.write(cfg.paths.sweep_summary)
    atomic_write_text(cfg.outputs.nll_plot, nll_plot_csv(summary))
    rows = [{"job": name, **asdict(job)} for name, job in summary.jobs.items()]
    figure = Path(cfg.outputs.figures_dir) / f"{parent.sweep_name}_nll_vs_k.png"
    atomic_savefig(nll_vs_k_figure(rows), figure, dpi=120)
    prune_job_figures(cfg.outputs.figures_dir, parent.sweep_name, figure, summary.jobs)
    out: dict[str, Any] = summary.to_dict()
    out["files"] = {
        "sweep_json": str(cfg.paths.sweep_summary),
        "nll_plot": str(cfg.outputs.nll_plot),
        "figure": str(figure),
    }
    tracker = tracker if tracker is not None else Tracker.from_config(cfg.tracking)
    if tracker is not None and parent.run_id is not None:
        registry = cfg.registry.name if cfg.registry.enabled else None
        out["registered"] = log_parent(tracker, parent.run_id, summary, figure, registry)
    selection = summary.selection
    log.info(
        "sweep %s: selected %s (K=%d, val NLL %.4f, test NLL %.4f)",
        parent.sweep_name,
        selection["job"],
        selection["n_components"],
        selection["val_nll"],
        selection["test_nll"],
    )
    return out


def samples_figure_file(figures_dir: str | Path, sweep_name: str, job: str) -> Path:
    """Where job ``job`` of sweep ``sweep_name`` copies its samples figure."""
    return Path(figures_dir) / f"{sweep_name}_{job}_samples.png"


def prune_job_figures(
    figures_dir: str | Path, sweep_name: str, nll_figure: Path, jobs: Mapping[str, Any]
) -> list[Path]:
    """Keep the sweep's figures (its NLL-vs-K figure and its jobs' samples figures) on the
    sweep's manifest and delete those it listed before that belong to no job of it now."""
    files = [nll_figure] + [samples_figure_file(figures_dir, sweep_name, job) for job in jobs]
    return replace_figures(figures_dir, f"train-{sweep_name}", [f for f in files if f.is_file()])


def sweep_metrics(summary: SweepSummary) -> list[tuple[str, float, int]]:
    """``(key, value, step = K)`` of the parent's NLL-vs-K and mode-collapse curves."""
    out = []
    for job in summary.jobs.values():
        values = {
            "sweep/val_nll": job.val_nll,
            "sweep/test_nll": job.test_nll,
            **{f"sweep/{k}": job.mode.get(k) for k in MODE_STATISTICS},
            "sweep/collapsed": float(job.collapsed),
        }
        out += [(k, float(v), job.n_components) for k, v in values.items() if v is not None]
    return out


def log_parent(
    tracker: Tracker,
    run_id: str,
    summary: SweepSummary,
    figure: Path,
    registry: str | None,
) -> dict[str, str] | None:
    """The parent's curves, selection, summary, figure and table; registers the selected
    model as ``registry`` (once per selected model); ends the parent run."""
    tracker.log_points(run_id, sweep_metrics(summary))
    selection = summary.selection
    tracker.log_metrics(
        run_id,
        {
            "sweep/selected_k": float(selection["n_components"]),
            "sweep/selected_val_nll": float(selection["val_nll"]),
            "sweep/selected_test_nll": float(selection["test_nll"]),
        },
    )
    tracker.set_tags(run_id, {T.SELECTED_JOB: selection["job"]})
    tracker.log_dict(run_id, summary.to_dict(), "sweep.json")
    tracker.log_artifacts(run_id, [(figure, "figures")])
    tracker.log_dict(run_id, nll_table(summary), "nll_vs_k_table.json")
    registered = register_selected(tracker, run_id, summary, registry) if registry else None
    tracker.finish(run_id)
    return registered


def nll_table(summary: SweepSummary) -> dict[str, list[Any]]:
    """Column-wise NLL-vs-K table (``nll_vs_k_table.json`` of the parent)."""
    jobs = list(summary.jobs.items())
    table: dict[str, list[Any]] = {
        "n_components": [j.n_components for _, j in jobs],
        "job": [name for name, _ in jobs],
        "val_nll": [j.val_nll for _, j in jobs],
        "test_nll": [j.test_nll for _, j in jobs],
    }
    for key in MODE_STATISTICS:
        table[key] = [j.mode.get(key) for _, j in jobs]
    table["collapsed"] = [bool(j.collapsed) for _, j in jobs]
    table["selected"] = [bool(j.selected) for _, j in jobs]
    return table


def register_selected(
    tracker: Tracker, run_id: str, summary: SweepSummary, registry: str
) -> dict[str, str]:
    """Register the selected job's network as ``registry`` from the parent run, unless this
    parent already registered this very model (tag ``tdcr.registered``)."""
    name = summary.selected_job
    job = summary.jobs[name]
    marker = f"{name}:{sha256_json(job.model_dir)[:8]}"
    previous = tracker.tags(run_id).get(T.REGISTERED, "")
    if previous.startswith(marker + "@"):
        return {"name": registry, "version": previous.rsplit("@", 1)[1]}
    version = register_network(
        tracker.client,
        load_network(job.network_file),
        run_id=run_id,
        name=registry,
        version_tags={"n_components": str(job.n_components), "val_nll": f"{job.val_nll:.6f}"},
    )
    tracker.set_tags(run_id, {T.REGISTERED: f"{marker}@{version}"})
    return {"name": registry, "version": version}
