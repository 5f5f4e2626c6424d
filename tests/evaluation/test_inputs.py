"""What an evaluation takes in: the sweep's models, timing records, the baselines' inputs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import pytest

from tdcr_mdn.bench.mdn import measure_latency
from tdcr_mdn.evaluation import (
    EvaluationSettings,
    baseline_inputs,
    sweep_models,
    timing_records,
)
from tdcr_mdn.models import MixtureDensityNetwork
from tests.evaluation.arcs import ROBOT, SETTINGS


@dataclass
class _Job:
    """A stand-in for ``tdcr_mdn.tracking.artifacts.SweepJob``: a dataclass with a URI."""

    uri: str
    n_components: int

    def checkpoint_uri(self, tracking: bool) -> str:
        if self.uri == "missing":
            raise FileNotFoundError("missing.pt does not exist")
        return self.uri


def test_sweep_models_keep_what_loads_and_fits(arc_data: dict) -> None:
    jobs = {"k01": _Job("k01", 1), "k02": _Job("missing", 2), "k09": _Job("k09", 9)}
    summary = SimpleNamespace(jobs=jobs, dead_weight=0.02)
    three = MixtureDensityNetwork(3, 1, width=4, depth=1, robot_config=ROBOT)
    networks = {"k01": arc_data["nets"][1], "k09": three}
    skipped: dict[str, str] = {}
    models, dead_weight = sweep_models(
        summary, networks.__getitem__, arc_data["test"], skipped, tracking=False
    )
    assert [m.job for m in models] == ["k01"] and dead_weight == 0.02
    assert models[0].record == {"uri": "k01", "n_components": 1}
    assert "missing.pt does not exist" in skipped["sweep/k02"]
    assert "n_tendons=3" in skipped["sweep/k09"]
    assert sweep_models(None, networks.__getitem__, arc_data["test"], {}, tracking=False) == (
        [],
        None,
    )


def test_timing_records_from_a_benchmark_report(arc_data: dict, tmp_path: Path) -> None:
    bench = {"records": [{"case": "mdn", "path": "torch", "batch": 64, "us_per_config": 3.0}]}
    (tmp_path / "mdn.json").write_text(json.dumps(bench))
    net, test = arc_data["nets"][1], arc_data["test"]

    def measure(*args, **kwargs):
        raise AssertionError("a benchmark report is given: nothing to measure")

    skipped: dict[str, str] = {}
    records = timing_records(tmp_path / "mdn.json", measure, net, test, SETTINGS, skipped)
    assert records == bench["records"] and not skipped
    with pytest.raises(FileNotFoundError, match="bench_report="):
        timing_records(tmp_path / "none.json", measure, net, test, SETTINGS, skipped)
    skipped = {}
    records = timing_records(None, measure_latency, net, test, SETTINGS, skipped)
    assert [r["batch"] for r in records] == list(SETTINGS.latency_batch_sizes)
    assert "bench" in skipped


def test_baseline_inputs_need_a_training_split_and_the_models_robot(
    arc_data: dict, tmp_path: Path
) -> None:
    net = arc_data["nets"][1]
    none = EvaluationSettings(baselines=())
    assert baseline_inputs(none, tmp_path, ROBOT, net, {}) == (None, None)
    skipped: dict[str, str] = {}
    with pytest.raises(ValueError, match="physics baselines need the robot"):
        baseline_inputs(SETTINGS, tmp_path / "none", {"name": "other"}, net, skipped)
    assert "no training split" in skipped["baselines"]
