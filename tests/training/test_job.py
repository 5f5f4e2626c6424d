"""A training job's identity and folder: keyed by what it computes, skipped, resumed or reset."""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from tdcr_mdn.tracking.artifacts import JobResult, JobState
from tdcr_mdn.training.job import job_config, job_key, open_job
from tdcr_mdn.training.sweep import ParentRun

HASHES = {"train": {"points": "aa"}, "test": {"points": "bb"}}


def cfg(**changes):
    base = {
        "seed": 0,
        "model": {"n_components": 3, "width": 16},
        "datamodule": {"data_dir": "/data/nano", "batch_size": 8},
        "paths": {"root_dir": "/somewhere"},
        "tracking": {"uri": "sqlite:///x.db"},
        "threads": 1,
        "force": False,
        "sweep_name": "s",
    }
    return OmegaConf.merge(base, changes)


def test_the_key_is_what_the_job_computes() -> None:
    relevant = job_config(cfg())
    assert set(relevant) == {"seed", "model", "datamodule"}
    assert "data_dir" not in relevant["datamodule"]  # the data is keyed by its content
    key = job_key(cfg(), HASHES)
    # where things go, how fast, and what the sweep is called do not change it
    moved = cfg(paths={"root_dir": "/elsewhere"}, threads=2, sweep_name="t")
    assert job_key(moved, HASHES) == key
    assert job_key(cfg(datamodule={"data_dir": "/copy/of/nano"}), HASHES) == key
    assert job_key(cfg(model={"width": 32}), HASHES) != key
    assert job_key(cfg(), {**HASHES, "test": {"points": "cc"}}) != key


def result(folder: Path, key: str, parent_key: str | None) -> JobResult:
    return JobResult(
        job="k03",
        key=key,
        parent_key=parent_key,
        run_id=None,
        n_components=3,
        n_tendons=4,
        metrics={"best/val/nll": -9.0, "test/nll": -9.1},
        collapsed=False,
        epochs=2,
        best_epoch=1,
        resumed_from_epoch=None,
        train_seconds=1.0,
        model_dir=str(folder),
    )


def test_a_finished_job_is_skipped_and_joins_the_new_multirun(tmp_path: Path) -> None:
    folder = tmp_path / "k03"
    folder.mkdir()
    result(folder, "key1", "old-parent").write(folder / "result.json")
    parent = ParentRun(key="new-parent", sweep_name="s")
    job = open_job(folder, "k03", "key1", parent, force=False, owner=True)
    assert job.finished is not None and job.finished.parent_key == "new-parent"
    assert JobResult.read(folder / "result.json").parent_key == "new-parent"
    # a rank that only trains reads but never writes
    result(folder, "key1", "old-parent").write(folder / "result.json")
    open_job(folder, "k03", "key1", parent, force=False, owner=False)
    assert JobResult.read(folder / "result.json").parent_key == "old-parent"


def test_an_unfinished_job_resumes_and_a_changed_one_starts_afresh(tmp_path: Path) -> None:
    folder = tmp_path / "k03"
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "checkpoints" / "last.ckpt").write_bytes(b"x")
    JobState(key="key1", job="k03", run_id="run-1").write(folder / "state.json")
    job = open_job(folder, "k03", "key1", None, force=False, owner=True)
    assert job.finished is None and job.state is not None and job.state.run_id == "run-1"
    assert job.last_checkpoint.is_file()
    # other parameters: the folder is cleared (only by the owner)
    open_job(folder, "k03", "key2", None, force=False, owner=False)
    assert job.last_checkpoint.is_file()
    fresh = open_job(folder, "k03", "key2", None, force=False, owner=True)
    assert fresh.state is None and not job.last_checkpoint.exists() and folder.is_dir()
    # force: even a finished job with the same key starts afresh
    result(folder, "key2", None).write(folder / "result.json")
    forced = open_job(folder, "k03", "key2", None, force=True, owner=True)
    assert forced.finished is None and not (folder / "result.json").exists()
