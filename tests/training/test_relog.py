"""A finished job is logged into a store that lacks it (parent, children, curves, files,
registry) without retraining; a store that holds it gets nothing twice."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from mlflow.tracking import MlflowClient
from omegaconf import DictConfig

from tdcr_mdn.cli import train
from tdcr_mdn.data.toy import write_toy_dataset
from tdcr_mdn.tracking.artifacts import JobHistory, JobResult
from tdcr_mdn.training.sweep import start_parent, summarize
from tests.helpers.configs import TINY_TRAINING
from tests.helpers.paths import CONF_DIR

SWEEP = [
    *TINY_TRAINING,
    "trainer.max_epochs=3",
    "sweep=n_components",
    "sweep_name=relog",
    "registry.name=tdcr-mdn-relog",
]
JOB_FILES = ("checkpoints/best.ckpt", "checkpoints/last.ckpt", "mdn.pt")


def cfg_for(root: Path, *overrides: str) -> DictConfig:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("train", overrides=[f"paths.root_dir={root}", *SWEEP, *overrides])


def run_sweep(root: Path, uri: str, monkeypatch: pytest.MonkeyPatch) -> list[dict]:
    """The nano sweep K = 1, 2 against the store ``uri`` (as ``MLFLOW_TRACKING_URI``)."""
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    cfg = cfg_for(root)
    parent = start_parent(cfg, SWEEP, {"model.n_components": "1,2"})
    results = [train.run(cfg_for(root, f"model.n_components={k}"), parent=parent) for k in (1, 2)]
    summarize(cfg, parent)
    return results


def sweep_runs(uri: str) -> tuple[list, dict]:
    """``(parents, {child name: [children]})`` of the sweep in every experiment of ``uri``."""
    client = MlflowClient(uri)
    ids = [e.experiment_id for e in client.search_experiments()]
    runs = client.search_runs(ids, filter_string="tags.`tdcr.stage` = 'train-sweep'")
    parents = [r for r in runs if r.data.params.get("sweep_name") == "relog"]
    children: dict[str, list] = {}
    for parent in parents:
        for run in client.search_runs(
            ids, filter_string=f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'"
        ):
            children.setdefault(run.info.run_name, []).append(run)
    return parents, children


def curve(uri: str, run_id: str, key: str = "val/nll") -> list[tuple[int, float]]:
    return sorted((m.step, m.value) for m in MlflowClient(uri).get_metric_history(run_id, key))


def versions(uri: str) -> list[str]:
    found = MlflowClient(uri).search_model_versions("name = 'tdcr-mdn-relog'")
    return sorted(v.version for v in found)


@pytest.mark.slow
def test_a_sweep_against_another_store_logs_its_finished_jobs_without_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_toy_dataset(tmp_path / "data" / "nano", n_train=24, n_test=4)
    store_a = f"sqlite:///{tmp_path / 'a' / 'mlflow.db'}"
    store_b = f"sqlite:///{tmp_path / 'b' / 'mlflow.db'}"
    first = run_sweep(tmp_path, store_a, monkeypatch)
    assert [r["skipped"] for r in first] == [False, False]
    folders = [Path(r["model_dir"]) for r in first]
    stamps = {f / name: (f / name).stat().st_mtime_ns for f in folders for name in JOB_FILES}
    _, children_a = sweep_runs(store_a)
    assert all(JobHistory.read(f / "history.json") is not None for f in folders)

    # store B: no training (the job files are untouched), yet parent, children, curves,
    # files and a registered model
    again = run_sweep(tmp_path, store_b, monkeypatch)
    assert [r["skipped"] for r in again] == [True, True]
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    parents_b, children_b = sweep_runs(store_b)
    assert len(parents_b) == 1 and sorted(children_b) == ["k01", "k02"]
    client_b = MlflowClient(store_b)
    for name, (child,) in children_b.items():
        (trained,) = children_a[name]
        assert child.info.status == "FINISHED" and child.data.tags["tdcr.status"] == "done"
        assert child.data.tags["tdcr.relogged_from"] == trained.info.run_id
        assert child.data.params == trained.data.params
        assert len(curve(store_b, child.info.run_id)) >= 3  # one value per epoch
        assert curve(store_b, child.info.run_id) == curve(store_a, trained.info.run_id)
        assert child.data.metrics["best/val/nll"] == trained.data.metrics["best/val/nll"]
        files = {a.path for a in client_b.list_artifacts(child.info.run_id, "checkpoints")}
        assert "checkpoints/mdn.pt" in files
        assert {a.path for a in client_b.list_artifacts(child.info.run_id, "figures")}
    assert versions(store_b)
    # result.json names the run of the store it was last logged into
    assert {JobResult.read(f / "result.json").run_id for f in folders} == {
        run.info.run_id for (run,) in children_b.values()
    }

    # store A again: everything is there already, so nothing is logged twice
    before = (sweep_runs(store_a), versions(store_a))
    histories = {n: curve(store_a, run.info.run_id) for n, (run,) in children_a.items()}
    third = run_sweep(tmp_path, store_a, monkeypatch)
    assert [r["skipped"] for r in third] == [True, True]
    parents_a, children_after = sweep_runs(store_a)
    assert len(parents_a) == 1 and len(before[0][0]) == 1
    for key in ("selected/val_nll", "val_nll/k01", "val_nll"):  # the parent's, a child's
        run_id = parents_a[0].info.run_id if "/" in key else children_a["k01"][0].info.run_id
        assert len(MlflowClient(store_a).get_metric_history(run_id, key)) == 1, key
    assert {n: [r.info.run_id for r in runs] for n, runs in children_after.items()} == {
        n: [r.info.run_id for r in runs] for n, runs in children_a.items()
    }
    assert {n: curve(store_a, run.info.run_id) for n, (run,) in children_after.items()} == (
        histories
    )
    assert versions(store_a) == before[1]
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
