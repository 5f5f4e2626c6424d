"""The planning study: every environment's task records pooled into one report.

``make plan-study`` runs ``tdcr-plan`` in each environment with several optimiser seeds
(records under ``<study_dir>/<objective>/<env>/tasks/``); :func:`study_summary` reads
whatever tasks have finished (a study can be read while it runs: the counts say how far it
got) and gives per environment and pooled over all of them the report of
:func:`tdcr_mdn.planning.report.summarize`: solved / solvable, the initial -> optimised
table (point bound, ``P_robot``, simulated robot), and BO against each baseline paired
over every (task, seed) with a Wilcoxon signed-rank test.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from tdcr_mdn.config import path_name
from tdcr_mdn.io import atomic_savefig, read_json
from tdcr_mdn.planning.figures import COLORS, LABELS, fit_value_axis, summary_legend
from tdcr_mdn.planning.report import summarize


def study_records(
    study_dir: str | os.PathLike[str], objective: str, envs: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """Per environment: ``planned`` (the tasks of its set, from ``tasks.json``; None when
    it has not started) and ``records`` (the finished ones, in the set's order)."""
    out: dict[str, dict[str, Any]] = {}
    path_name("objective", objective)
    for env in envs:
        folder = Path(study_dir) / objective / path_name("envs[]", env)
        task_set = read_json(folder / "tasks.json")
        names = [t["name"] for t in task_set["tasks"]] if task_set else []
        for name in names:
            path_name(f"{folder / 'tasks.json'}: task name", name)
        records = [read_json(folder / "tasks" / f"{name}.json") for name in names]
        records = [r for r in records if r is not None]
        wrong = sorted({r.get("objective") for r in records} - {objective})
        if wrong:
            raise ValueError(f"{folder}: records optimise {wrong}, the study is {objective!r}")
        out[env] = {"planned": len(names) if task_set else None, "records": records}
    return out


def study_summary(by_env: Mapping[str, Mapping[str, Any]], objective: str) -> dict[str, Any]:
    """The study's report from :func:`study_records`: per environment and ``pooled``."""
    envs = {}
    for env, entry in by_env.items():
        records = entry["records"]
        envs[env] = {
            "tasks_planned": entry["planned"],
            "tasks_finished": len(records),
            **(summarize(records) if records else {}),
        }
    everything = [r for entry in by_env.values() for r in entry["records"]]
    pooled = summarize(everything) if everything else {}
    return {
        "objective": objective,
        "environments": envs,
        "pooled": {"tasks_finished": len(everything), **pooled},
    }


def _mean(row: Mapping[str, Any] | None, quantity: str) -> float:
    if not row:
        return float("nan")
    value = row.get(quantity)
    if quantity == "simulated":
        return float("nan") if value is None else float(value["pooled"]["p"])
    mean = value["mean"] if value else None
    return float("nan") if mean is None else float(mean)


def study_figure(summary: Mapping[str, Any]) -> Any:
    """Per environment and trajectory: the mean point bound, mean ``P_robot`` and the
    simulated robot's pooled collision rate."""
    envs = [e for e, s in summary["environments"].items() if s.get("table")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), layout="constrained")
    panels = (
        ("mean trajectory point bound", "point_bound", True),
        (r"mean $P_\mathrm{robot}$ (fresh estimate)", "p_robot", False),
        ("simulated-robot collision rate (pooled)", "simulated", False),
    )
    names = [n for n in COLORS if any(n in summary["environments"][e]["table"] for e in envs)]
    width, x = 0.8 / max(len(names), 1), np.arange(len(envs))
    for ax, (label, quantity, log_scale) in zip(axes, panels, strict=True):
        drawn = []
        for j, name in enumerate(names):
            values = [_mean(summary["environments"][e]["table"].get(name), quantity) for e in envs]
            offset = (j - (len(names) - 1) / 2) * width
            ax.bar(x + offset, values, width=width, color=COLORS[name], label=LABELS[name])
            drawn += values
        ax.set_ylabel(label)
        fit_value_axis(ax, drawn, log_scale)
        ax.set_xlim(-0.5, len(x) - 0.5)  # every environment's slot, bars of 0 or NaN too
        ax.set_xticks(x, envs)
    summary_legend(fig, axes[0])
    fig.suptitle(f"planning study, objective {summary['objective']}")
    return fig


def write_study_figure(summary: Mapping[str, Any], path: str | os.PathLike[str]) -> Path | None:
    """Draw :func:`study_figure` to ``path`` (None: no environment has a solved task)."""
    if not any(s.get("table") for s in summary["environments"].values()):
        return None
    fig = study_figure(summary)
    try:
        return atomic_savefig(fig, path, dpi=120)
    finally:
        plt.close(fig)
