"""tdcr-train-risk then tdcr-risk on the nano data: files, reports, MLflow runs, registry."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from tdcr_mdn.cli import risk, simulate, train_risk
from tdcr_mdn.data import load_split, write_split
from tdcr_mdn.data.split import dataset_sha256
from tdcr_mdn.io import json_ready
from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.models.actuation import ActuationEnsemble
from tdcr_mdn.threads import compute_threads
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.registry import load_actuation
from tests.helpers.configs import compose_config
from tests.helpers.headline import check_headline

# seconds, not minutes: few points per fit, a small network, two members, a short training
TRAIN_RISK_FAST = [
    "data=nano",
    "fit.max_points=128",
    "actuation.n_components=2",
    "actuation.width=8",
    "actuation.depth=1",
    "actuation.max_epochs=40",
    "actuation.patience=20",
    "actuation.memory_widths=[5.0e-4,1.0e-3]",
]
# one environment, three short motions, a handful of rollouts and samples
RISK_FAST = [
    "environments=[obstacle]",
    "motions.n_paths=3",
    "motions.n_waypoints=4",
    "motions.candidates=60",
    "n_rollouts=4",
    "n_samples=50",
    "resolution_paths=1",
]
REGISTERED = "tdcr-risk-cli-test"
EXPERIMENT = "tdcr-risk-cli-test"
SCORE_KEYS = {
    "n",
    "ece",
    "brier",
    "spearman",
    "above_upper_fraction",
    "significantly_above_fraction",
    "below_lower_fraction",
    "mean_interval_width",
    "above_upper_expected",
    "bins",
}
PREDICTORS = {"robot_risk", "point_bound", "cosserat_margin"}


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    with compute_threads(1):
        yield


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A project root with ``data/nano/{train,test}`` (the protocol's starts included)."""
    root = tmp_path_factory.mktemp("risk")
    simulate.run(
        compose_config(
            "simulate",
            "data=nano",
            f"paths.root_dir={root}",
            "tracking.enabled=false",
            "progress=false",
        )
    )
    return root


def _tiny_mdn(file: Path) -> Path:
    """An untrained MDN for the point-bound baseline (its calibration is not the subject)."""
    robot = OmegaConf.to_container(compose_config("risk").robot, resolve=True)
    torch.manual_seed(0)
    net = MixtureDensityNetwork(
        4,
        2,
        width=8,
        depth=1,
        input_mean=[0.01] * 4,
        input_scale=[0.01] * 4,
        output_mean=[0.0, 0.0, 0.1],
        output_scale=[0.03, 0.03, 0.05],
        robot_config=robot,
    )
    return net.eval().save(file)


def _ece(predicted: list[float], observed: list[float]) -> float:
    """Expected calibration error over ten equal-width bins (a bin's upper edge belongs to
    the next bin, 1.0 to the last)."""
    p, r = np.asarray(predicted), np.asarray(observed)
    which = np.minimum((p * 10).astype(int), 9)
    gaps = [
        abs(p[which == b].mean() - r[which == b].mean()) * (which == b).sum()
        for b in np.unique(which)
    ]
    return float(sum(gaps)) / len(p)


def _runs(client, stage: str) -> list:
    experiment = client.get_experiment_by_name(EXPERIMENT)
    return client.search_runs(
        [experiment.experiment_id], filter_string=f"tags.`{T.STAGE}` = '{stage}'"
    )


def test_train_risk_then_risk_writes_reports_and_tracks_runs(root: Path, mlflow_uri: str) -> None:
    from mlflow.tracking import MlflowClient

    tracking = [f"tracking.uri={mlflow_uri}", f"tracking.experiment={EXPERIMENT}"]
    cfg = compose_config(
        "train_risk",
        f"paths.root_dir={root}",
        *tracking,
        f"registry.name={REGISTERED}",
        *TRAIN_RISK_FAST,
    )
    summary = train_risk.run(cfg)

    # --- the model and what it was trained on
    split = load_split(root / "data" / "nano" / "train")
    model_file = root / "models" / "risk" / "actuation.pt"
    ensemble = ActuationEnsemble.load(model_file)
    assert [m.memory_width for m in ensemble.members] == [5e-4, 1e-3]  # the split has starts
    assert ensemble.robot_config == OmegaConf.to_container(cfg.robot, resolve=True)
    assert [m.n_components for m in ensemble.members] == [2, 2]
    captures = {
        (i, int(m)) for i in range(split.n_configs) for m in np.unique(split.cloud_trials(i))
    }
    assert summary["fit"]["captures"] == len(captures) == split.n_configs * split.n_trials
    assert 0.5 <= summary["fit"]["usable_fraction"] <= summary["fit"]["converged_fraction"] <= 1
    assert summary["data"] == {"split": str(split.path), "sha256": dataset_sha256(split)}
    members = summary["training"]["members"]
    assert len(members) == 2 and all("history" not in m for m in members)
    assert summary["training"]["best_val_nll"] == pytest.approx(
        np.mean([m["best_val_nll"] for m in members])
    )
    report = json.loads((root / "reports" / "risk_model.json").read_text())
    assert report == json_ready(summary)
    numbers = check_headline(root / "reports" / "risk_model.json")
    assert numbers["members"] == 2 and numbers["best_val_nll"] == report["training"]["best_val_nll"]
    # the error of the means, measured on the validation configurations, travels with it
    error = summary["training"]["model_error"]
    np.testing.assert_allclose(1e-6 * np.array(error["covariance_mm2"]), ensemble.model_error)
    assert error["configs"] >= 1 and numbers["model_error_sd_mm"] == error["sd_mm_max"] > 0
    assert error["sd_mm_max"] == pytest.approx(max(error["sd_mm"]))
    # the fit's own error, measured by split-half refits, and deconvolved in training
    noise = summary["fit"]["noise"]
    assert noise["measured"] and 10 <= noise["captures"] <= noise["tried"] <= len(captures)
    assert summary["training"]["deconvolved"] is True
    assert numbers["fit_noise_sd_mm"] == noise["sd_mm_max"] == pytest.approx(max(noise["sd_mm"]))
    assert noise["scale"] > 0 and len(noise["split_half_sd_mm"]) == 4
    with np.load(root / "models" / "risk" / "fitted_captures.npz") as fits:
        assert float(fits["noise_scale"]) == noise["scale"]
        assert fits["covariance"].shape == (len(captures), 4, 4)
        config, trial = fits["config"], fits["trial"]
        assert {(int(c), int(t)) for c, t in zip(config, trial, strict=True)} == captures
        np.testing.assert_array_equal(fits["commanded"], split.configs[config].astype(np.float64))
        np.testing.assert_array_equal(
            fits["starts"], split.starts[config, trial].astype(np.float64)
        )
        assert fits["effective"].shape == (len(captures), 4)
    figure = root / "reports" / "figures" / "risk" / "offsets.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 10_000

    # --- the train-risk run and the registered model
    client = MlflowClient(mlflow_uri)
    (trained,) = _runs(client, "train-risk")
    assert trained.info.status == "FINISHED"
    assert trained.data.tags[T.DATA] == str(split.path)
    assert trained.data.tags[T.DATA_SHA] == dataset_sha256(split)
    assert trained.data.params["actuation.width"] == "8" and trained.data.params["seed"] == "0"
    metrics = trained.data.metrics
    assert metrics["risk/best_val_nll"] == pytest.approx(summary["training"]["best_val_nll"])
    assert metrics["risk/fit/captures"] == len(captures)
    assert metrics["risk/model_error/sd_mm_max"] == pytest.approx(max(error["sd_mm"]))
    assert metrics["risk/fit/noise/sd_mm_max"] == pytest.approx(noise["sd_mm_max"])
    assert metrics["risk/fit/usable_fraction"] == pytest.approx(summary["fit"]["usable_fraction"])
    for i, member in enumerate(members):
        val = client.get_metric_history(trained.info.run_id, f"risk/member{i}/val_nll")
        train = client.get_metric_history(trained.info.run_id, f"risk/member{i}/train_nll")
        assert len(val) == len(train) >= member["best_epoch"] + 1
        best = min(val, key=lambda m: (m.value, m.step))
        assert best.step == member["best_epoch"]
        assert best.value == pytest.approx(member["best_val_nll"], rel=1e-6)
    artifacts = {a.path for a in client.list_artifacts(trained.info.run_id)}
    assert {"risk_model.json", "figures", "model_file"} <= artifacts
    assert [a.path for a in client.list_artifacts(trained.info.run_id, "model_file")] == [
        "model_file/actuation.pt"
    ]
    (version,) = client.search_model_versions(f"name = '{REGISTERED}'")
    assert version.run_id == trained.info.run_id
    registered = load_actuation(f"models:/{REGISTERED}/{version.version}", tracking_uri=mlflow_uri)
    assert len(registered.members) == 2
    np.testing.assert_array_equal(registered.model_error, ensemble.model_error)
    for a, b in zip(registered.members, ensemble.members, strict=True):
        assert a.config == b.config
        pairs = zip(a.state_dict().values(), b.state_dict().values(), strict=True)
        assert all(torch.equal(x, y) for x, y in pairs)

    # --- tdcr-risk with the registered model
    mdn = _tiny_mdn(root / "mdn.pt")
    risk_cfg = compose_config(
        "risk",
        f"paths.root_dir={root}",
        *tracking,
        f"checkpoint.uri={mdn}",
        f"risk_model=models:/{REGISTERED}/{version.version}",
        *RISK_FAST,
    )
    result = risk.run(risk_cfg)
    metrics_file = root / "reports" / "risk.json"
    written = json.loads(metrics_file.read_text())
    assert written == json_ready(result)  # NaN (e.g. a constant Spearman) as null
    keys = {"pooled", "environments", "model_uri", "risk_model", "n_paths", "definition"}
    assert set(written) == keys
    numbers = check_headline(metrics_file, at_least=5)
    assert (
        numbers["motions"] == 3
        and numbers["robot_risk_ece"] == written["pooled"]["robot_risk"]["ece"]
    )
    assert written["model_uri"] == str(mdn)
    assert written["risk_model"] == f"models:/{REGISTERED}/{version.version}"
    assert written["n_paths"] == 3 and set(written["pooled"]) == PREDICTORS
    assert all(set(s) == SCORE_KEYS and s["n"] == 3 for s in written["pooled"].values())
    (env,) = written["environments"].values()
    assert set(written["environments"]) == {"obstacle"} and env["name"] == "obstacle"
    assert env["n_paths"] == 3 and env["free_space"] == "outside" and env["triangles"] > 100
    assert PREDICTORS | {"resolution", "unconverged_rollouts", "seconds"} <= set(env)
    assert env["resolution"]["n"] == 1 and env["resolution"]["waypoints"] == [4, 8]
    assert "rows" not in env["resolution"]

    # the per-motion table: intervals hold their estimates, the scores follow from it
    rows = json.loads((root / "reports" / "risk" / "motions.json").read_text())
    assert len(rows) == 3 and {r["environment"] for r in rows} == {"obstacle"}
    for row in rows:
        assert row["n_waypoints"] == 4
        assert row["robot_risk_lower"] <= row["robot_risk"] <= row["robot_risk_upper"]
        assert row["observed_lower"] <= row["observed"] <= row["observed_upper"]
        assert row["n_rollouts"] + row["n_unconverged"] == 4
        assert row["cosserat_margin"] in (0.0, 1.0) and row["point_bound"] >= 0.0
    observed = [r["observed"] for r in rows]
    for name in PREDICTORS:
        predicted = [r[name] for r in rows]
        score = written["pooled"][name]
        assert score["ece"] == pytest.approx(_ece(predicted, observed), abs=1e-12)
        brier = np.mean(
            [(p - o) ** 2 + o * (1 - o) for p, o in zip(predicted, observed, strict=True)]
        )
        assert score["brier"] == pytest.approx(brier, abs=1e-12)
        assert sum(b["n"] for b in score["bins"]) == 3
    upper = [r["robot_risk_upper"] for r in rows]
    above = np.mean([o > u + 1e-12 for o, u in zip(observed, upper, strict=True)])
    assert written["pooled"]["robot_risk"]["above_upper_fraction"] == pytest.approx(above)
    low = [r["observed_lower"] for r in rows]
    significant = np.mean([lo > u + 1e-12 for lo, u in zip(low, upper, strict=True)])
    assert written["pooled"]["robot_risk"]["significantly_above_fraction"] == pytest.approx(
        significant
    )
    for figure in ("reliability.png", "scatter.png"):
        path = root / "reports" / "risk" / figure
        assert path.read_bytes()[:4] == b"\x89PNG" and path.stat().st_size > 10_000

    # --- the risk run
    (validated,) = _runs(client, "risk")
    assert validated.info.status == "FINISHED"
    assert validated.data.tags[T.MODEL_URI] == str(mdn)
    assert validated.data.params["risk_model"] == f"models:/{REGISTERED}/{version.version}"
    assert validated.data.params["n_rollouts"] == "4"
    pooled = written["pooled"]["robot_risk"]
    assert validated.data.metrics["risk/pooled/robot_risk/ece"] == pytest.approx(pooled["ece"])
    assert validated.data.metrics["risk/environments/obstacle/n_paths"] == 3
    assert not any("/bins" in key for key in validated.data.metrics)
    artifacts = {a.path for a in client.list_artifacts(validated.info.run_id, "figures")}
    assert artifacts == {"figures/reliability.png", "figures/scatter.png"}
    assert "risk.json" in {a.path for a in client.list_artifacts(validated.info.run_id)}


def test_a_split_without_starts_trains_members_without_memory(root: Path) -> None:
    """Imported captures whose approach is unknown: as many members, none with a memory."""
    nano = load_split(root / "data" / "nano" / "train")
    imported = root / "data" / "imported" / "train"
    write_split(
        imported,
        configs=nano.configs,
        offsets=nano.offsets,
        points=nano.points,
        trial=nano.trial,
        meta={k: v for k, v in nano.meta.items() if k != "arrays"},
    )
    assert load_split(imported).starts is None
    out = root / "no-starts"
    cfg = compose_config(
        "train_risk",
        f"paths.root_dir={root}",
        "tracking.enabled=false",
        f"split_path={imported}",
        f"outputs.model={out}/actuation.pt",
        f"outputs.fits={out}/fits.npz",
        f"outputs.summary={out}/summary.json",
        f"outputs.figure={out}/offsets.png",
        *TRAIN_RISK_FAST,
    )
    summary = train_risk.run(cfg)
    ensemble = ActuationEnsemble.load(out / "actuation.pt")
    assert [m.memory_width for m in ensemble.members] == [None, None]
    assert all(m.memory_head is None for m in ensemble.members)
    assert summary["training"]["memory_widths"] == [None, None]
    with np.load(out / "fits.npz") as fits:
        assert "starts" not in fits.files


def test_train_risk_refuses_a_split_of_another_robot(root: Path) -> None:
    cfg = compose_config(
        "train_risk",
        f"paths.root_dir={root}",
        "tracking.enabled=false",
        "robot.length=0.25",
        *TRAIN_RISK_FAST,
    )
    with pytest.raises(ValueError, match=r"robot='tdcr_4tendon' is not the robot of .*nano/train"):
        train_risk.run(cfg)


def test_train_risk_names_the_command_that_makes_a_missing_data_set(tmp_path: Path) -> None:
    cfg = compose_config("train_risk", f"paths.root_dir={tmp_path}", "tracking.enabled=false",
                         *TRAIN_RISK_FAST, "data=paper")  # fmt: skip
    with pytest.raises(ValueError) as err:
        train_risk.run(cfg)
    assert f"{tmp_path}/data/paper/train: split folder does not exist" in str(err.value)
    assert f"`tdcr-simulate data=paper paths.data_dir={tmp_path}/data`" in str(err.value)
    assert f"`tdcr-import <capture_dir> <csv> {tmp_path}/data/paper/train`" in str(err.value)
