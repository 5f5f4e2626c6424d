"""Selection rule and job naming of the sweep bookkeeping."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from omegaconf import OmegaConf

from tdcr_mdn.tracking.artifacts import SweepJob, SweepSummary
from tdcr_mdn.tracking.runs import params_of
from tdcr_mdn.training.job import job_name
from tdcr_mdn.training.sweep import (
    ParentRun,
    nll_plot_csv,
    prune_job_figures,
    samples_figure_file,
    selected_job,
    swept_keys_of,
)
from tests.helpers.dvc_plots import needed_columns


def row(job: str, k: int, val: float, test: float, collapsed: bool = False) -> dict:
    return {"job": job, "n_components": k, "val_nll": val, "test_nll": test, "collapsed": collapsed}


def test_selection_lowest_val_without_collapse_ties_to_fewer_k() -> None:
    rows = [
        row("k01", 1, -10.0, -10.0),
        row("k02", 2, -12.000, -11.0),
        row("k03", 3, -12.005, -13.0),  # within the tie tolerance of the best: K=2 wins
        row("k04", 4, -12.5, -14.0, collapsed=True),  # best val but collapsed
    ]
    assert selected_job(rows, tie_tolerance=0.01) == "k02"
    assert selected_job(rows, tie_tolerance=0.0) == "k03"
    # the test NLL never matters
    swapped = [{**r, "test_nll": -r["test_nll"]} for r in rows]
    assert selected_job(swapped, tie_tolerance=0.0) == "k03"
    # everything collapsed: fall back to all models
    assert selected_job([{**r, "collapsed": True} for r in rows], 0.0) == "k04"


def test_job_names_and_swept_keys() -> None:
    cfg = OmegaConf.create({"model": {"n_components": 3, "depth": 2}})
    assert job_name(cfg, None) == "k03"
    keys = swept_keys_of(["model.depth=2,3", "data=nano"], {"model.n_components": "range(1,11)"})
    assert keys == ["model.depth", "model.n_components"]
    parent = ParentRun(key="x", sweep_name="s", swept_keys=keys)
    assert job_name(cfg, parent) == "k03-depth=2"
    assert ParentRun.from_json(parent.to_json()) == parent


def test_flatten_for_params() -> None:
    flat = params_of({"a": {"b": 1, "c": [1, 2]}, "d": [{"e": 1}], "f": None})
    assert flat == {"a.b": "1", "a.c": "[1, 2]", "d.0.e": "1", "f": "None"}


def test_the_nll_table_has_the_columns_of_dvc_yaml_plot_and_marks_the_selected_k() -> None:
    def job(k: int, selected: bool) -> SweepJob:
        mode = {"effective_k": float(k), "min_weight": 0.2, "dead_fraction": 0.0}
        return SweepJob(
            k, -8.0 - k, -7.9 - k, False, 10, 9, mode, mode, [1 / k] * k, f"m/k{k:02d}", None,
            selected=selected,
        )  # fmt: skip

    summary = SweepSummary(
        "n", "key", None, {"job": "k02"}, {"k01": job(1, False), "k02": job(2, True)}
    )
    rows = list(csv.DictReader(io.StringIO(nll_plot_csv(summary))))
    assert needed_columns()["reports/plots/nll_vs_k/n_components.csv"] <= set(rows[0])
    assert [r["selected"] for r in rows] == ["0", "1"]
    assert [float(r["test_nll"]) for r in rows] == [-8.9, -9.9]


def test_a_sweep_deletes_the_figures_of_its_removed_jobs(tmp_path: Path) -> None:
    """K = 1..3 then K = 1: the figures of k02 and k03 go; another sweep's figures and a
    file nobody listed stay."""
    nll = tmp_path / "nk" / "nll_vs_k.png"
    other = samples_figure_file(tmp_path, "smoke", "k02")
    assert other == tmp_path / "smoke" / "k02_samples.png"
    for file in (nll, other, tmp_path / "nk" / "mine.png"):
        file.parent.mkdir(exist_ok=True)
        file.write_bytes(b"png")
    jobs = {f"k0{k}": None for k in (1, 2, 3)}
    for job in jobs:
        samples_figure_file(tmp_path, "nk", job).write_bytes(b"png")
    assert prune_job_figures(tmp_path, "nk", nll, jobs) == []
    smoke_nll = tmp_path / "smoke" / "nll_vs_k.png"
    assert prune_job_figures(tmp_path, "smoke", smoke_nll, {}) == []
    removed = prune_job_figures(tmp_path, "nk", nll, {"k01": None})
    assert sorted(p.name for p in removed) == ["k02_samples.png", "k03_samples.png"]
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*.png")) == [
        "nk/k01_samples.png",
        "nk/mine.png",
        "nk/nll_vs_k.png",
        "smoke/k02_samples.png",
    ]
