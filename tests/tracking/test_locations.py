"""A copied or moved SQLite store keeps its artifacts: every location follows the store file."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from tdcr_mdn.cli import train
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.locations import follow_store, local_location
from tdcr_mdn.tracking.registry import load_network, register_network
from tdcr_mdn.tracking.runs import Tracker, open_store
from tests.helpers.nano_project import NanoProject, build_nano_project, tracking_env


def tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder`` with its size and modification time."""
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def dump(db: Path) -> str:
    with sqlite3.connect(db) as con:
        return "\n".join(con.iterdump())


def project(root: Path, network) -> tuple[Tracker, str]:
    """A store in ``root`` with a run holding a file and a registered model."""
    root.mkdir()
    tracker = Tracker.connect(f"sqlite:///{root / 'mlflow.db'}", "exp", str(root / "mlartifacts"))
    run_id = tracker.create_run("trained", {})
    (root / "notes.txt").write_text("kept")
    tracker.log_artifacts(run_id, [(root / "notes.txt", "files")])
    register_network(tracker.client, network, run_id=run_id, name="copied")
    tracker.finish(run_id)
    return tracker, run_id


def test_a_copied_store_reads_and_writes_its_own_artifacts(tmp_path, monkeypatch, network):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    original = tmp_path / "original"
    _, run_id = project(original, network)
    copy = tmp_path / "elsewhere" / "copy"
    shutil.copytree(original, copy)
    moved_away = tmp_path / "gone"
    original.rename(moved_away)  # nothing may read or write the original folder
    before = tree(moved_away)

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{copy / 'mlflow.db'}")  # it wins
    tracker = Tracker.connect(None, "exp", str(copy / "mlartifacts"))
    old = tracker.client.get_run(run_id)
    assert local_location(old.info.artifact_uri).is_relative_to(copy / "mlartifacts")
    local = tracker.client.download_artifacts(run_id, "files/notes.txt", str(tmp_path))
    assert Path(local).read_text() == "kept"
    assert load_network("models:/copied/1").n_components == network.n_components
    new = tracker.create_run("in the copy", {})
    (tmp_path / "new.txt").write_text("new")
    tracker.log_artifacts(new, [(tmp_path / "new.txt", None)])
    assert (copy / "mlartifacts" / new / "artifacts" / "new.txt").is_file()

    assert not original.exists() and tree(moved_away) == before
    assert original.as_uri() not in dump(copy / "mlflow.db")
    exp = tracker.client.get_experiment(tracker.experiment_id)
    assert exp.tags[T.STORE_DB] == str((copy / "mlflow.db").resolve())
    # opened again: nothing more to re-point
    assert follow_store(MlflowClient(tracker.uri), (copy / "mlflow.db").resolve()) == []


def test_locations_outside_the_store_folder_stay_where_they_are(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    shared = tmp_path / "shared-artifacts"
    (tmp_path / "a").mkdir()
    tracker = Tracker.connect(f"sqlite:///{tmp_path / 'a' / 'mlflow.db'}", "exp", str(shared))
    run_id = tracker.create_run("r", {})
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'b' / 'mlflow.db'}")
    uri = open_store(None)
    run = MlflowClient(uri).get_run(run_id)
    assert local_location(run.info.artifact_uri).is_relative_to(shared)


@pytest.mark.slow
def test_a_copied_nano_project_trains_into_its_own_store(tmp_path, tmp_path_factory):
    nano = build_nano_project(tmp_path_factory.getbasetemp())
    copy = NanoProject(tmp_path / "copy", f"sqlite:///{tmp_path / 'copy' / 'mlflow.db'}", {}, {})
    shutil.copytree(nano.root, copy.root)
    before = tree(nano.root)
    with tracking_env(copy.tracking_uri):
        result = train.run(copy.compose("train", "model.n_components=1", "sweep_name=in_copy"))
        registered = load_network("models:/tdcr-mdn-nano/1", tracking_uri=copy.tracking_uri)
    assert registered.n_components >= 1
    client = MlflowClient(copy.tracking_uri)
    run = client.get_run(result["run_id"])
    assert local_location(run.info.artifact_uri).is_relative_to(copy.root / "mlartifacts")
    assert {a.path for a in client.list_artifacts(run.info.run_id, "checkpoints")}
    assert tree(nano.root) == before  # nothing was written into the original project
    # no location names the original (params keep the paths a stage was run with)
    assert (nano.root / "mlartifacts").as_uri() not in dump(copy.root / "mlflow.db")
