"""tdcr-simulate end to end on the nano preset, with a temporary MLflow store."""

from __future__ import annotations

from pathlib import Path

import mlflow
import pytest
from hydra import compose, initialize_config_dir

from tdcr_mdn.cli import simulate
from tdcr_mdn.data import load_split
from tests.helpers.headline import check_headline
from tests.helpers.paths import CONF_DIR


def _cfg(tmp: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(
            config_name="simulate",
            overrides=[
                "data=nano",
                f"paths.root_dir={tmp}",
                "progress=false",
                f"tracking.uri=sqlite:///{tmp}/mlflow.db",
                *overrides,
            ],
        )


def test_composed_defaults() -> None:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="simulate")
    assert cfg.data.name == "default" and cfg.uncertainty.name == "hysteresis"
    assert len(cfg.sensor.cameras) == 2 and cfg.robot.name == "tdcr_4tendon"
    for preset in ("nano", "default", "paper"):
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            assert compose(config_name="simulate", overrides=[f"data={preset}"]).data.name == preset


def test_run_nano_end_to_end(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    cfg = _cfg(tmp_path)
    summary = simulate.run(cfg)
    train = load_split(tmp_path / "data" / "nano" / "train")
    test = load_split(tmp_path / "data" / "nano" / "test")
    assert (train.n_configs, test.n_configs) == (6, 2)
    assert train.meta["uncertainty"]["name"] == "hysteresis"
    assert train.meta["robot"]["name"] == "tdcr_4tendon"
    assert summary["counts"]["points"] == train.n_points + test.n_points
    assert not summary["reused"] and summary["counts"]["points_per_capture"] > 300
    assert (tmp_path / "reports" / "simulate_nano.png").stat().st_size > 10_000
    assert (tmp_path / "reports" / "simulate_nano.json").is_file()
    headline = check_headline(tmp_path / "reports" / "simulate_nano.json")
    assert headline["configs"] == 8 and headline["points"] == summary["counts"]["points"]

    runs = mlflow.search_runs(experiment_names=[cfg.tracking.experiment])
    assert len(runs) == 1
    row = runs.iloc[0]
    assert row["tags.tdcr.data_sha256"] == summary["data_sha256"]  # the tdcr.* vocabulary
    assert row["tags.tdcr.stage"] == "simulate"
    assert row["params.data.n_starts"] == "4"
    assert row["params.sensor.cameras.0.name"] == "left"
    assert row["metrics.simulate/configs"] == 8
    assert "metrics.simulate/dropped_unconverged" in row
    artifacts = mlflow.artifacts.list_artifacts(run_id=row["run_id"])
    assert {"simulate_nano.png", "simulate_nano.json"} <= {a.path for a in artifacts}

    again = simulate.run(cfg)  # finished data set: reused, same hash
    assert again["reused"] and again["data_sha256"] == summary["data_sha256"]
    assert len(mlflow.search_runs(experiment_names=[cfg.tracking.experiment])) == 2

    other = simulate.run(_cfg(tmp_path, "uncertainty=none", "tracking.enabled=false"))
    assert not other["reused"] and other["data_sha256"] != summary["data_sha256"]
