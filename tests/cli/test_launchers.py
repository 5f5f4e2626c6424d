"""The cluster launchers (``pip install -e '.[cluster]'``): a nano K sweep through submitit and
through Ray makes one MLflow parent with a child per job and its summary, whatever
environment the workers start with; the SLURM preset composes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tdcr_mdn.cli.callbacks import PARENT_ENV, PARENT_FILE, SweepCallback, parent_of_job
from tdcr_mdn.data.toy import write_toy_dataset
from tests.helpers.configs import TINY_TRAINING, compose_config

NOT_INSTALLED = "the cluster extra is not installed (pip install -e '.[cluster]')"
SWEEP = [*TINY_TRAINING, "trainer.max_epochs=2", "model.n_components=1,2", "registry.enabled=false"]


def test_the_parent_reaches_a_job_without_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a Ray cluster's worker starts with an environment of its own: here, an empty variable
    monkeypatch.setenv(PARENT_ENV, "")
    cfg = compose_config(
        "train",
        "tracking.enabled=false",
        "sweep=n_components",
        f"hydra.sweep.dir={tmp_path}",
        hydra=True,
    )
    SweepCallback().on_multirun_start(cfg)
    sent = os.environ[PARENT_ENV]
    assert json.loads((tmp_path / PARENT_FILE).read_text()) == json.loads(sent)
    monkeypatch.setenv(PARENT_ENV, "")
    parent = parent_of_job(tmp_path)
    assert parent is not None and parent.to_json() == sent
    assert parent.sweep_name == "n_components" and parent.swept_keys == ["model.n_components"]
    assert parent_of_job(None) is None and parent_of_job(tmp_path / "other") is None
    monkeypatch.setenv(PARENT_ENV, sent)  # the environment, where it arrives, comes first
    (tmp_path / PARENT_FILE).write_text("not json")
    assert parent_of_job(tmp_path).to_json() == sent


def test_slurm_preset_extends_submitit_slurm() -> None:
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason=NOT_INSTALLED)
    cfg = compose_config(
        "train",
        "sweep=n_components",
        "hydra/launcher=slurm",
        "hydra.launcher.partition=gpu",
        "hydra.launcher.gpus_per_node=1",
        "hydra.launcher.timeout_min=120",
        hydra=True,
    )
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert (launcher.partition, launcher.gpus_per_node, launcher.timeout_min) == ("gpu", 1, 120)
    assert launcher.tasks_per_node == 1 and launcher.cpus_per_task == 4


# ---------------------------------------------------------------------- two-job sweeps
def _sweep(root: Path, name: str, *launcher: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0", "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false"}
    args = [f"paths.root_dir={root}", *SWEEP, f"sweep_name={name}", *launcher]
    return subprocess.run(
        [sys.executable, "-m", "tdcr_mdn.cli.train", "-m", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=False,
    )


def _check_sweep(root: Path, mlflow_uri: str, name: str) -> None:
    from mlflow.tracking import MlflowClient

    report = json.loads((root / "reports" / "sweeps" / f"{name}.json").read_text())
    assert report["sweep"] == name and sorted(report["jobs"]) == ["k01", "k02"]
    client = MlflowClient(mlflow_uri)
    parent = report["parent_run_id"]
    kids = client.search_runs(
        [client.get_run(parent).info.experiment_id],
        filter_string=f"tags.`mlflow.parentRunId` = '{parent}'",
    )
    assert sorted(r.info.run_name for r in kids) == ["k01", "k02"]
    assert all(r.info.status == "FINISHED" for r in kids)
    assert client.get_run(parent).info.status == "FINISHED"


@pytest.fixture
def root(tmp_path: Path) -> Path:
    write_toy_dataset(tmp_path / "data" / "nano", n_train=24, n_test=4)
    return tmp_path


@pytest.mark.slow
def test_submitit_local_sweep(root: Path, mlflow_uri: str) -> None:
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason=NOT_INSTALLED)
    proc = _sweep(root, "cli_submitit", "hydra/launcher=submitit_local", "threads=1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    _check_sweep(root, mlflow_uri, "cli_submitit")
    # the jobs ran in submitit's own worker processes
    assert list(root.glob("multirun/train/*/.submitit/*/*_result.pkl"))


@pytest.mark.slow
def test_ray_sweep_on_a_local_instance(root: Path, mlflow_uri: str) -> None:
    pytest.importorskip("hydra_plugins.hydra_ray_launcher", reason=NOT_INSTALLED)
    proc = _sweep(
        root,
        "cli_ray",
        "hydra/launcher=ray",
        "++hydra.launcher.ray.init.num_cpus=2",
        "++hydra.launcher.ray.init.include_dashboard=false",
        # the workers get an empty TDCR_SWEEP_PARENT, as on a cluster whose workers do not
        # inherit the driver's environment: the parent must come from the sweep folder
        f"++hydra.launcher.ray.init.runtime_env={{env_vars:{{{PARENT_ENV}:''}}}}",
        "threads=1",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    _check_sweep(root, mlflow_uri, "cli_ray")
