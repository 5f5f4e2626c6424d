"""evaluate_model and its steps on synthetic arc data with true backbones and tiny trained MDNs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tdcr_mdn.bench.mdn import measure_latency
from tdcr_mdn.data import load_split
from tdcr_mdn.evaluation import (
    EvaluationReport,
    EvaluationSettings,
    evaluate_model,
    subsample_clouds,
    timing_records,
)
from tdcr_mdn.models import MixtureDensityNetwork
from tests.evaluation.arcs import NOISE, ROBOT, SETTINGS, ArcRobot, write_arc_split


def test_model_and_data_must_match(arc_data: dict, tmp_path: Path) -> None:
    three = MixtureDensityNetwork(3, 1, width=4, depth=1, robot_config=ROBOT)
    with pytest.raises(ValueError, match=r"n_tendons=4.*n_tendons=3"):
        evaluate_model(three, arc_data["test"], settings=SETTINGS)
    other = load_split(write_arc_split(tmp_path / "other", 3, seed=5, robot={"name": "other"}))
    with pytest.raises(ValueError, match="robot 'other' differs from the model's robot"):
        evaluate_model(arc_data["nets"][1], other, settings=SETTINGS)


def test_oracle_on_a_seeded_subsample(report: EvaluationReport) -> None:
    oracle = report.oracle
    assert oracle is not None and oracle.n_components == 2
    assert (oracle.points_per_configuration == SETTINGS.oracle_points).all()
    # in-sample EM flatters the oracle, cross-fitting penalises it
    assert (oracle.oracle.in_sample < oracle.oracle.cross_fitted).all()
    assert oracle.in_sample.mean > oracle.cross_fitted.mean
    assert oracle.in_sample.per_configuration == pytest.approx(
        oracle.model_nll - oracle.oracle.in_sample
    )


def test_exact_physics_tube_recovers_the_noise(report: EvaluationReport) -> None:
    cc = report.baselines["constant_curvature"]
    # the nominal arc sits between the two trials (+-15 % bend), so sigma exceeds the
    # 1.5 mm noise but stays within the bend spread at the tip
    assert NOISE < cc.fit.sigma < 6e-3
    assert cc.evaluated.all()
    cosserat = report.baselines["cosserat"]
    assert not cosserat.evaluated[0] and cosserat.evaluated[1:].all()
    assert len(cosserat.metrics.nll.per_configuration) == len(report.index) - 1
    assert cc.metrics.shape is not None and cc.metrics.shape.tip_error.mean() < 0.01
    table = {r["model"]: r for r in report.baseline_table()}
    assert table["cosserat"]["n_configurations"] == len(report.index) - 1
    assert table["MDN K=2"]["nll_minus_mdn"] == 0.0
    assert table["constant_curvature"]["nll_minus_mdn"] == pytest.approx(
        cc.metrics.nll.per_point - report.model.nll.per_point
    )


def test_exact_physics_without_hysteresis_is_calibrated(tmp_path: Path) -> None:
    train = load_split(write_arc_split(tmp_path / "train", 24, seed=3, hysteresis=0.0))
    test = load_split(write_arc_split(tmp_path / "test", 8, seed=4, hysteresis=0.0))
    net = MixtureDensityNetwork(4, 1, width=4, depth=1, robot_config=ROBOT)
    report = evaluate_model(
        net,
        test,
        settings=EvaluationSettings(hdr_samples=4096, baselines=("constant_curvature",)),
        train_split=train,
        robot=ArcRobot(),
        oracle=False,
        timing=[],
    )
    tube = report.baselines["constant_curvature"]
    assert tube.fit.sigma == pytest.approx(NOISE, rel=0.1)
    assert tube.metrics.calibration_error < 0.03
    assert "oracle" in report.skipped


def test_sweep_rows_sorted_by_k_with_mode_statistics(report: EvaluationReport) -> None:
    assert [r["n_components"] for r in report.sweep] == [1, 2, 3]
    for row in report.sweep:
        assert 1.0 - 1e-9 <= row["mode/effective_k"] <= row["n_components"] + 1e-9
        assert 0.0 <= row["mode/dead_fraction"] <= 1.0 and row["val_nll"] == -1.0
    k2 = next(r for r in report.sweep if r["n_components"] == 2)
    assert k2["nll"] == pytest.approx(report.model.nll.per_point)


def test_imported_style_split_skips_shape_and_baselines(arc_data: dict, tmp_path: Path) -> None:
    split = load_split(write_arc_split(tmp_path / "capture", 4, seed=9, backbones=False))
    net = arc_data["nets"][1]
    timing = timing_records(None, measure_latency, net, split, SETTINGS, {})
    report = evaluate_model(net, split, settings=SETTINGS, timing=timing)
    assert report.model.shape is None and not report.baselines and report.k1 is None
    assert {"shape", "baseline/cosserat", "baseline/constant_curvature"} <= set(report.skipped)
    assert report.timing and report.timing[0]["case"] == "inline_latency"
    latency = re.compile(r"timing/inline_latency/predict/b1/t\d+/us_per_config")
    assert any(latency.fullmatch(k) for k in report.metrics())
    assert "shape/tip_error" not in report.metrics()


def test_subsample_is_seeded_and_bounded() -> None:
    rng = np.random.default_rng(0)
    clouds = [rng.normal(size=(n, 3)) for n in (5, 50, 500)]
    a, b = subsample_clouds(clouds, 40, seed=1), subsample_clouds(clouds, 40, seed=1)
    assert [len(c) for c in a] == [5, 40, 40]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[2], subsample_clouds(clouds, 40, seed=2)[2])
