"""The sweep parent's metrics mean what they say, and its description links the compare view."""

from __future__ import annotations

import json
import urllib.parse

from tdcr_mdn.tracking.artifacts import SweepJob, SweepSummary
from tdcr_mdn.training.sweep import metric_suffix, parent_note, sweep_metrics


def job(k: int, val: float, run_id: str | None = None) -> SweepJob:
    return SweepJob(
        n_components=k,
        val_nll=val,
        test_nll=val + 0.5,
        collapsed=False,
        epochs=3,
        best_epoch=2,
        mode={"effective_k": k - 0.1, "min_weight": 0.2, "dead_fraction": 0.0},
        val_mode={},
        mean_weights=[],
        model_dir=f"/m/k{k:02d}",
        run_id=run_id,
    )


def summary() -> SweepSummary:
    jobs = {"k01": job(1, -3.0, "r1"), "k02-depth=2": job(2, -3.5, "r2"), "k10": job(10, -3.4)}
    jobs["k02-depth=2"].selected = True
    selection = {"job": "k02-depth=2", "n_components": 2, "val_nll": -3.5, "test_nll": -3.0}
    return SweepSummary(
        sweep="n_components",
        parent_key="p",
        parent_run_id="parent",
        selection={**selection, "rule": "lowest", "dead_weight": 0.01},
        jobs=jobs,
    )


def test_per_job_values_have_explicit_names_and_the_selection_its_own() -> None:
    metrics = sweep_metrics(summary())
    assert metrics["val_nll/k01"] == -3.0 and metrics["val_nll/k10"] == -3.4
    assert metrics["test_nll/k02-depth_2"] == -3.0  # "=" is no metric character
    assert metrics["effective_k/k10"] == 9.9 and metrics["collapsed/k01"] == 0.0
    assert metrics["selected/n_components"] == 2.0
    assert metrics["selected/val_nll"] == -3.5 and metrics["selected/effective_k"] == 1.9
    assert not [k for k in metrics if k.startswith("sweep/")]
    assert metric_suffix("k03-width=[64, 128]") == "k03-width__64_ 128_"


def test_the_parent_description_names_the_selection_and_links_the_compare_view() -> None:
    note = parent_note(summary(), "7")
    assert "**k02-depth=2**" in note and "K = 1, 2, 10" in note
    link = note.split("](", 1)[1].split(")", 1)[0]
    path, query = link.split("?", 1)
    assert path == "#/compare-runs"
    fields = urllib.parse.parse_qs(query)
    assert json.loads(fields["runs"][0]) == ["r1", "r2"]  # the children with a run
    assert json.loads(fields["experiments"][0]) == ["7"]
    assert "](" not in parent_note(summary())  # no experiment: no link
