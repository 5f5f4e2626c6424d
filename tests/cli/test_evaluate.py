"""tdcr-evaluate: the nano sweep's evaluation run, other models and data sets, bad input."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from tdcr_mdn.cli import evaluate
from tdcr_mdn.data import load_split
from tdcr_mdn.data.importer import import_captures
from tdcr_mdn.data.toy import write_toy_dataset
from tdcr_mdn.models import MixtureDensityNetwork
from tests.helpers.headline import check_headline
from tests.helpers.nano_project import EVAL_FAST, NanoProject, build_nano_project, compose_config


@pytest.fixture(scope="module")
def nano(tmp_path_factory: pytest.TempPathFactory) -> NanoProject:
    return build_nano_project(tmp_path_factory.getbasetemp())


@pytest.fixture
def store(nano: NanoProject, monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("MLFLOW_TRACKING_URI", nano.tracking_uri)
    return nano.tracking_uri


def _client(uri: str) -> MlflowClient:
    return MlflowClient(uri)


def _eval_runs(client) -> list:
    exp = client.get_experiment_by_name("tdcr-mdn-adhoc/evaluate")
    return client.search_runs(
        [exp.experiment_id],
        filter_string="tags.`tdcr.stage` = 'evaluate'",
        order_by=["attributes.start_time ASC"],
    )


def test_composed_defaults() -> None:
    cfg = compose_config("evaluate")
    assert cfg.robot.name == "tdcr_4tendon" and cfg.data.name == "default"
    assert cfg.checkpoint.uri is None and cfg.checkpoint.k is None
    assert list(cfg.metrics.baselines) == ["constant_curvature", "cosserat"]
    assert len(cfg.metrics.levels) == 19 and cfg.metrics.levels[0] == 0.05


def test_selected_model_run_and_reports(nano: NanoProject, store: str) -> None:
    client = _client(store)
    run = client.get_run(nano.evaluation["run_id"])
    selected = nano.sweep["selection"]["job"]
    tags = run.data.tags
    assert tags["tdcr.stage"] == "evaluate" and tags["tdcr.model_job"] == selected
    assert tags["tdcr.sweep_parent_run_id"] == nano.sweep["parent_run_id"]
    assert tags["tdcr.model_run_id"] == nano.sweep["jobs"][selected]["run_id"]
    assert tags["tdcr.model_uri"].endswith(f"n_components/{selected}/mdn.pt")
    metrics = run.data.metrics
    for key in (
        "eval/nll",
        "eval/nll/config_median",
        "eval/nll/config_p90",
        "eval/calibration_error",
        "eval/oracle_gap/in_sample",
        "eval/oracle_gap/cross_fitted",
        "eval/oracle/points_per_configuration",
        "eval/shape/tip_error",
        "eval/shape/chamfer",
        "eval/baseline/cosserat/nll",
        "eval/baseline/cosserat/sigma",
        "eval/baseline/constant_curvature/calibration_error",
    ):
        assert np.isfinite(metrics[key]), key
    assert metrics["eval/oracle/points_per_configuration"] == 200  # the seeded subsample
    coverage = client.get_metric_history(run.info.run_id, "eval/hdr_coverage")
    assert sorted(m.step for m in coverage) == list(range(5, 100, 5))
    per_k = client.get_metric_history(run.info.run_id, "eval/sweep/nll")
    assert sorted(m.step for m in per_k) == [1, 2]
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"eval.json", "eval_reliability.csv", "tables", "figures"} <= artifacts
    figures = {a.path for a in client.list_artifacts(run.info.run_id, "figures")}
    assert {
        "figures/reliability.png",
        "figures/reliability_per_k.png",
        "figures/nll_histogram.png",
        "figures/oracle_gap.png",
        "figures/displacement_slice.png",
        "figures/baselines.png",
        "figures/samples_best_median_worst.png",
    } <= figures
    tables = {a.path for a in client.list_artifacts(run.info.run_id, "tables")}
    assert {"tables/baselines.json", "tables/mode_collapse.csv"} <= tables

    reports = nano.root / "reports"
    headline = json.loads((reports / "eval.json").read_text())
    assert headline["evaluation_run_id"] == run.info.run_id
    assert headline["nll"] == pytest.approx(metrics["eval/nll"])
    assert set(headline["per_k"]) == {"k01", "k02"}
    assert {"constant_curvature", "cosserat"} <= set(headline["baselines"])
    assert headline["tip_error_mm"] > 0  # simulated data carry the true backbones
    assert "bench" in headline["skipped"] and headline["timing"]
    numbers = check_headline(reports / "eval.json", at_least=10)
    assert numbers["nll"] == headline["nll"] and numbers["n_components"] == headline["n_components"]
    assert numbers["cosserat_nll"] == headline["baselines"]["cosserat"]["nll"]
    with open(reports / "plots" / "eval_reliability.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["level", "coverage"] and len(rows) == 19
    with open(reports / "plots" / "eval_per_k.csv", newline="") as f:
        assert [int(r["n_components"]) for r in csv.DictReader(f)] == [1, 2]
    assert (reports / "eval" / "figures" / "reliability.png").stat().st_size > 10_000


def test_model_k_and_registry_uri(nano: NanoProject, store: str) -> None:
    result = evaluate.run(nano.compose("evaluate", "checkpoint.k=2", "metrics.baselines=[]"))
    assert result["n_components"] == 2 and result["model"]["job"] == "k02"
    assert Path(result["files"]["metrics"]).name == "eval_k02.json"
    run = _client(store).get_run(result["run_id"])
    assert run.data.tags["tdcr.model_run_id"] == nano.sweep["jobs"]["k02"]["run_id"]

    version = nano.sweep["registered"]["version"]
    result = evaluate.run(
        nano.compose(
            "evaluate",
            f"checkpoint.uri=models:/tdcr-mdn-nano/{version}",
            "outputs.name=eval_registry",
            "metrics.baselines=[]",
            "per_k=false",
            "oracle=false",
        )
    )
    selected = nano.sweep["selection"]["job"]
    assert result["model"]["sweep_parent_run_id"] == nano.sweep["parent_run_id"]
    assert result["model"]["run_id"] == nano.sweep["jobs"][selected]["run_id"]
    assert "oracle_gap_cross_fitted" not in result and "per_k" not in result


def _capture_folder(split_path: Path, folder: Path) -> Path:
    """Write every trial of every configuration of a split as a PLY file plus the CSV."""
    split = load_split(split_path)
    folder.mkdir()
    lines = ["capture,d1,d2,d3,d4,trial"]
    for i in range(split.n_configs):
        cloud, trials = np.asarray(split.cloud(i)), np.asarray(split.cloud_trials(i))
        for t in np.unique(trials):
            name = f"c{i:02d}_t{t}.ply"
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud[trials == t]))
            assert o3d.io.write_point_cloud(str(folder / name), pcd)
            mm = [f"{v * 1e3:.6f}" for v in split.configs[i]]
            lines.append(",".join([name, *mm, str(t)]))
    (folder / "captures.csv").write_text("\n".join(lines) + "\n")
    return folder / "captures.csv"


def test_imported_capture_folder(nano: NanoProject, store: str, tmp_path: Path) -> None:
    table = _capture_folder(nano.root / "data" / "nano" / "test", tmp_path / "captures")
    lab = tmp_path / "lab" / "test"
    import_captures(tmp_path / "captures", table, lab, units="mm")
    split = load_split(lab)
    assert split.meta["source"] == "imported" and split.backbones is None
    selected = nano.sweep["selection"]["job"]
    checkpoint = nano.root / "models" / "n_components" / selected / "mdn.pt"
    result = evaluate.run(
        nano.compose(
            "evaluate",
            f"checkpoint.uri={checkpoint}",
            f"split_path={lab}",
            "outputs.name=eval_lab",
            "tracking.enabled=false",
        )
    )
    assert result["data"]["source"] == "imported" and result["run_id"] is None
    assert "backbones.npy" in result["skipped"]["shape"] and "tip_error_mm" not in result
    assert {"constant_curvature", "cosserat"} <= set(result["baselines"])  # no robot check
    assert result["model"]["run_id"] == nano.sweep["jobs"][selected]["run_id"]
    # the same points as the simulated test split: the same NLL, up to the float32 CSV
    assert result["nll"] == pytest.approx(nano.evaluation["nll"], abs=1e-3)
    assert (nano.root / "reports" / "eval_lab.json").is_file()


def test_physics_baselines_need_the_models_robot(tmp_path: Path) -> None:
    robot = OmegaConf.to_container(compose_config("evaluate").robot, resolve=True)  # as trained
    data = write_toy_dataset(tmp_path / "data" / "arcs", n_train=12, n_test=3, robot=robot)
    net = MixtureDensityNetwork(4, 2, width=8, depth=1, robot_config=robot)
    checkpoint = net.save(tmp_path / "mdn.pt")
    base = [
        f"paths.root_dir={tmp_path}",
        f"checkpoint.uri={checkpoint}",
        "data=nano",
        "data.name=arcs",
        "tracking.enabled=false",
        "per_k=false",
        "oracle=false",
        "metrics.tube_fit_configurations=6",
        "metrics.hdr_samples=512",
    ]
    bench = {"records": [{"case": "mdn", "path": "torch", "batch": 64, "us_per_config": 3.0}]}
    (tmp_path / "reports" / "bench").mkdir(parents=True)
    (tmp_path / "reports" / "bench" / "mdn.json").write_text(json.dumps(bench))
    bench_report = f"bench_report={tmp_path}/reports/bench/mdn.json"
    result = evaluate.run(compose_config("evaluate", *base, bench_report))
    assert result["timing"] == {"mdn/torch/b64/us_per_config": 3.0}  # tdcr-bench's figures
    assert result["baselines"]["cosserat"]["sigma_mm"] > 0
    assert "nll" in result["baselines"]["cosserat"]
    if "baseline/constant_curvature" not in result.get("skipped", {}):
        assert "constant_curvature" in result["baselines"]
    assert len(load_split(data / "test").configs) == result["n_configurations"]

    other = write_toy_dataset(tmp_path / "data" / "flat", n_train=4, n_test=2)
    flat = MixtureDensityNetwork(4, 1, width=4, depth=1, robot_config={"name": "toy_arc"})
    flat_file = flat.save(tmp_path / "flat.pt")
    with pytest.raises(ValueError, match="physics baselines need the robot"):
        evaluate.run(
            compose_config(
                "evaluate", *base, f"checkpoint.uri={flat_file}", f"split_path={other}/test"
            )
        )


@pytest.fixture
def bad_data(tmp_path: Path) -> Path:
    write_toy_dataset(tmp_path / "three", n_train=2, n_test=2, n_tendons=3)
    write_toy_dataset(tmp_path / "other", n_train=2, n_test=2, robot={"name": "other_robot"})
    return tmp_path


@pytest.mark.parametrize(
    ("overrides", "error", "match"),
    [
        (["split_path={bad}/three/test"], ValueError, r"n_tendons=3.*n_tendons=4"),
        (["split_path={bad}/other/test"], ValueError, "robot 'other_robot' differs"),
        (["checkpoint.uri={bad}/missing.pt"], FileNotFoundError, "checkpoint.uri=.*missing.pt"),
        (
            ["checkpoint.uri=models:/no-such-model/1"],
            ValueError,
            "checkpoint.uri='models:/no-such-model/1'",
        ),
        (["checkpoint.uri=runs:/0123456789abcdef/mdn.pt"], ValueError, "checkpoint.uri='runs:/"),
        (["metrics.levels=[0.0,0.5]"], ValueError, "levels"),
        (["metrics.levels=[0.5,1.5]"], ValueError, "levels"),
        (["checkpoint.k=7"], ValueError, r"checkpoint.k=7.*K=\[1, 2\]"),
        (["checkpoint.k=1", "checkpoint.uri=x.pt"], ValueError, "give one of them"),
        (
            ["data=paper"],
            ValueError,
            r"data/paper/test: split .*`tdcr-simulate data=paper .*`tdcr-import",
        ),
    ],
)
def test_bad_input_is_a_clear_error(
    nano: NanoProject, store: str, bad_data: Path, overrides, error, match
) -> None:
    cfg = nano.compose(
        "evaluate", "metrics.baselines=[]", *(o.format(bad=bad_data) for o in overrides)
    )
    with pytest.raises(error, match=match):
        evaluate.run(cfg)


def test_missing_sweep_summary_is_a_clear_error(tmp_path: Path) -> None:
    cfg = compose_config("evaluate", f"paths.root_dir={tmp_path}", "tracking.enabled=false")
    with pytest.raises(FileNotFoundError, match=r"checkpoint\.sweep='n_components': there is no"):
        evaluate.run(cfg)


@pytest.mark.slow  # a fresh interpreter plus two evaluations: about 20 s
def test_cli_multirun_over_k(nano: NanoProject, store: str) -> None:
    env = {**os.environ, "PYTHONHASHSEED": "0", "MLFLOW_TRACKING_URI": store}
    before = len(_eval_runs(_client(store)))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "tdcr_mdn.cli.evaluate",
            "-m",
            f"paths.root_dir={nano.root}",
            "checkpoint.k=1,2",
            "metrics.baselines=[]",
            "oracle=false",
            "outputs.dir=${paths.reports_dir}/cli",
            *EVAL_FAST,
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=240,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    for k in (1, 2):
        assert (
            json.loads((nano.root / "reports" / "cli" / f"eval_k{k:02d}.json").read_text())[
                "n_components"
            ]
            == k
        )
    assert len(_eval_runs(_client(store))) == before + 2
