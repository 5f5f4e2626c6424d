"""The evaluation pipeline on synthetic arc data with true backbones and a tiny trained MDN."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from tdcr_mdn.data import load_split, write_split
from tdcr_mdn.data.toy import arc_points
from tdcr_mdn.evaluation.pipeline import (
    EvaluationReport,
    EvaluationSettings,
    SweepModel,
    evaluate_model,
    measure_latency,
    subsample_clouds,
    timing_metrics,
)
from tdcr_mdn.models import MixtureDensityNetwork

LENGTH, TENDON_RADIUS, NOISE = 0.2, 0.01, 1.5e-3
ROBOT = {"name": "arc_test", "n_tendons": 4}


def _bend(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    phi = 2 * np.pi * np.arange(d.shape[1]) / d.shape[1]
    pull = d @ np.stack((np.cos(phi), np.sin(phi)), axis=1) * (2.0 / d.shape[1])
    return np.hypot(pull[:, 0], pull[:, 1]) / TENDON_RADIUS, np.arctan2(pull[:, 1], pull[:, 0])


def nominal_backbones(d: np.ndarray, n_nodes: int = 41) -> np.ndarray:
    """The arc each displacement commands, ``[B, n_nodes, 3]`` m (no hysteresis)."""
    angle, direction = _bend(np.asarray(d, dtype=np.float64))
    s = np.broadcast_to(np.linspace(0.0, LENGTH, n_nodes), (len(d), n_nodes))
    return arc_points(angle, direction, s, LENGTH)


def write_arc_split(
    path: Path,
    n_configs: int,
    *,
    seed: int,
    hysteresis: float = 0.15,
    n_trials: int = 2,
    points_per_trial: int = 150,
    backbones: bool = True,
    robot: dict | None = None,
) -> Path:
    """Arcs bent by ``(1 +- hysteresis)`` per trial, points uniform along the arc plus
    isotropic noise ``NOISE``; ``backbones.npy`` holds each trial's true arc."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 0.006, size=(n_configs, 4))
    angle, direction = _bend(d)
    factors = np.linspace(1 - hysteresis, 1 + hysteresis, n_trials)
    nodes = np.broadcast_to(np.linspace(0.0, LENGTH, 41), (n_configs, 41))
    true = np.stack([arc_points(angle * f, direction, nodes, LENGTH) for f in factors], 1)
    points, trial = [], []
    for m, f in enumerate(factors):
        s = rng.uniform(0.0, LENGTH, size=(n_configs, points_per_trial))
        pts = arc_points(angle * f, direction, s, LENGTH)
        points.append(pts + NOISE * rng.standard_normal(pts.shape))
        trial.append(np.full((n_configs, points_per_trial), m, dtype=np.int32))
    per = n_trials * points_per_trial
    write_split(
        path,
        configs=d.astype(np.float32),
        offsets=np.arange(n_configs + 1, dtype=np.int64) * per,
        points=np.concatenate(points, 1).reshape(-1, 3).astype(np.float32),
        trial=np.concatenate(trial, 1).reshape(-1),
        meta={"source": "simulated", "seed": seed, "robot": robot or ROBOT},
        backbones=true.astype(np.float32) if backbones else None,
    )
    return path


class ArcRobot:
    """A robot whose physics models are the exact commanded arcs (a perfect baseline)."""

    n_tendons = 4

    def constant_curvature(self, d: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(nominal_backbones(d))

    def solve_displacements(self, d: np.ndarray, check_limits: bool = True) -> SimpleNamespace:
        positions = torch.from_numpy(nominal_backbones(d))
        positions[0] = math.nan  # the first configuration "does not converge"
        return SimpleNamespace(positions=positions)


def train_network(split, k: int, steps: int = 250, seed: int = 0) -> MixtureDensityNetwork:
    torch.manual_seed(seed)
    d = np.asarray(split.configs, dtype=np.float64)
    points = np.asarray(split.points, dtype=np.float64)
    net = MixtureDensityNetwork(
        4,
        k,
        width=32,
        depth=2,
        input_mean=d.mean(0),
        input_scale=d.std(0),
        output_mean=points.mean(0),
        output_scale=points.std(0),
        robot_config=split.meta["robot"],
    )
    clouds = torch.from_numpy(np.array(split.points, dtype=np.float32).reshape(len(d), -1, 3))
    dd = torch.from_numpy(d.astype(np.float32))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        idx = torch.randint(0, clouds.shape[1], (96,), generator=gen)
        loss = -net.mixture(dd).log_prob(clouds[:, idx]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net.eval()


@pytest.fixture(scope="module")
def arc_data(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("arcs")
    train = load_split(write_arc_split(root / "train", 40, seed=1))
    test = load_split(write_arc_split(root / "test", 10, seed=2))
    nets = {k: train_network(train, k) for k in (1, 2, 3)}
    return {"root": root, "train": train, "test": test, "nets": nets}


SETTINGS = EvaluationSettings(
    hdr_samples=2048, oracle_points=200, shape_samples=600, figure_samples=300, latency_repeats=3
)


@pytest.fixture(scope="module")
def report(arc_data: dict) -> EvaluationReport:
    nets = arc_data["nets"]
    return evaluate_model(
        nets[2],
        arc_data["test"],
        settings=SETTINGS,
        train_split=arc_data["train"],
        robot=ArcRobot(),
        sweep_models=[SweepModel(f"k{k:02d}", n, {"val_nll": -1.0}) for k, n in nets.items()],
    )


def test_settings_reject_bad_levels_and_keys() -> None:
    with pytest.raises(ValueError, match="levels"):
        EvaluationSettings(levels=(0.0, 0.5))
    with pytest.raises(ValueError, match="levels"):
        EvaluationSettings.from_mapping({"levels": [0.5, 1.2]})
    with pytest.raises(ValueError, match="unknown keys"):
        EvaluationSettings.from_mapping({"hdr_sample": 10})
    with pytest.raises(ValueError, match="baselines"):
        EvaluationSettings(baselines=("kinematic",))
    with pytest.raises(ValueError, match="oracle_points"):
        EvaluationSettings(oracle_points=0)


def test_model_and_data_must_match(arc_data: dict, tmp_path: Path) -> None:
    three = MixtureDensityNetwork(3, 1, width=4, depth=1, robot_config=ROBOT)
    with pytest.raises(ValueError, match=r"n_tendons=4.*n_tendons=3"):
        evaluate_model(three, arc_data["test"], settings=SETTINGS)
    other = load_split(write_arc_split(tmp_path / "other", 3, seed=5, robot={"name": "other"}))
    with pytest.raises(ValueError, match="robot 'other' differs from the model's robot"):
        evaluate_model(arc_data["nets"][1], other, settings=SETTINGS)


def test_metrics_tables_and_headline(report: EvaluationReport, arc_data: dict) -> None:
    test = arc_data["test"]
    metrics = report.metrics()
    assert all(math.isfinite(v) for v in metrics.values())
    assert metrics["n_components"] == 2 and metrics["n_configurations"] == test.n_configs
    assert metrics["n_points"] == test.n_points
    for key in (
        "nll",
        "nll/config_median",
        "nll/config_p90",
        "calibration_error",
        "oracle_gap/in_sample",
        "oracle_gap/cross_fitted",
        "shape/tip_error",
        "shape/chamfer",
        "shape/energy",
        "baseline/cosserat/nll",
        "baseline/constant_curvature/calibration_error",
        "baseline/k1/nll",
    ):
        assert key in metrics, key
    rows = report.configuration_table()
    assert [r["configuration"] for r in rows] == list(range(test.n_configs))
    worst = report.worst_configurations()
    assert [r["nll"] for r in worst] == sorted((r["nll"] for r in rows), reverse=True)[:5]
    reliability = report.reliability_table()
    labels = {r["model"] for r in reliability}
    assert {"MDN K=2", "MDN K=1", "cosserat", "constant_curvature", "sweep k03"} <= labels
    assert len(reliability) == len(labels) * len(SETTINGS.levels)
    headline = report.headline()
    json.dumps(headline)  # plain JSON
    assert headline["nll"] == pytest.approx(metrics["nll"])
    assert set(headline["per_k"]) == {"k01", "k02", "k03"}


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


def test_every_figure(report: EvaluationReport) -> None:
    figures = report.figures()
    assert set(figures) == {
        "reliability",
        "reliability_per_k",
        "nll_histogram",
        "oracle_gap",
        "displacement_slice",
        "baselines",
        "samples_best_median_worst",
    }
    picks = report.representative_configurations()
    per_config = report.model.nll.per_configuration
    assert per_config[picks["best"]] == per_config.min()
    assert per_config[picks["worst"]] == per_config.max()


def test_imported_style_split_skips_shape_and_baselines(arc_data: dict, tmp_path: Path) -> None:
    split = load_split(write_arc_split(tmp_path / "capture", 4, seed=9, backbones=False))
    report = evaluate_model(arc_data["nets"][1], split, settings=SETTINGS)
    assert report.model.shape is None and not report.baselines and report.k1 is None
    assert {"shape", "baseline/cosserat", "baseline/constant_curvature"} <= set(report.skipped)
    assert report.timing and report.timing[0]["case"] == "inline_latency"
    assert "timing/inline_latency/predict/b1/us_per_config" in report.metrics()
    assert "shape/tip_error" not in report.metrics()


def test_subsample_is_seeded_and_bounded() -> None:
    rng = np.random.default_rng(0)
    clouds = [rng.normal(size=(n, 3)) for n in (5, 50, 500)]
    a, b = subsample_clouds(clouds, 40, seed=1), subsample_clouds(clouds, 40, seed=1)
    assert [len(c) for c in a] == [5, 40, 40]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[2], subsample_clouds(clouds, 40, seed=2)[2])


def test_inline_latency_records(arc_data: dict) -> None:
    net = arc_data["nets"][1]
    records = measure_latency(net, np.zeros((3, 4)), batch_sizes=(1, 8), repeats=2)
    assert [r["batch"] for r in records] == [1, 8]
    assert all(r["us_per_config"] > 0 and r["configs_per_s"] > 0 for r in records)
    bench = [{"case": "mdn", "path": "torch", "batch": 64, "us_per_config": 2.0, "ok": True}]
    assert timing_metrics(bench) == {"timing/mdn/torch/b64/us_per_config": 2.0}
