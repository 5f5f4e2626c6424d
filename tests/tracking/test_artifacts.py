"""Typed job and sweep records, and the one model lookup (resolve_model)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.artifacts import (
    JobHistory,
    JobResult,
    JobState,
    ModelRef,
    SweepJob,
    SweepSummary,
    resolve_model,
    select_model,
    sweep_summary_path,
)


def sweep_job(k: int, model_dir: Path, *, selected: bool = False, run_id: str | None = None):
    return SweepJob(
        n_components=k,
        val_nll=-9.0 - k,
        test_nll=-9.1 - k,
        collapsed=False,
        epochs=3,
        best_epoch=2,
        mode={"effective_k": float(k)},
        val_mode={"effective_k": float(k)},
        mean_weights=[1.0 / k] * k,
        model_dir=str(model_dir),
        run_id=run_id,
        selected=selected,
    )


def write_summary(tmp_path: Path, *, runs: dict[str, str] | None = None) -> Path:
    runs = runs or {}
    jobs = {
        f"k{k:02d}": sweep_job(
            k, tmp_path / f"k{k:02d}", selected=k == 2, run_id=runs.get(f"k{k:02d}")
        )
        for k in (1, 2, 3)
    }
    summary = SweepSummary(
        sweep="s",
        parent_key="pk",
        parent_run_id="parent-run",
        selection={"job": "k02", "n_components": 2, "dead_weight": 0.01},
        jobs=jobs,
    )
    path = tmp_path / "sweeps" / "n_components.json"  # the default checkpoint.sweep's summary
    summary.write(path)
    return path


def test_records_round_trip_and_name_what_is_wrong(tmp_path: Path) -> None:
    state = JobState(key="abc", job="k01", run_id=None, parent_key="p")
    state.write(tmp_path / "state.json")
    assert JobState.read(tmp_path / "state.json") == state
    assert JobState.read(tmp_path / "absent.json") is None
    (tmp_path / "bad.json").write_text('{"key": "abc", "colour": 1}')
    with pytest.raises(ValueError, match=r"bad\.json.*missing fields \['job'\].*unknown fields"):
        JobState.read(tmp_path / "bad.json")
    (tmp_path / "torn.json").write_text('{"key": ')
    with pytest.raises(ValueError, match=r"torn\.json: not valid JSON"):
        JobResult.read(tmp_path / "torn.json")


def test_summary_round_trip_and_selection(tmp_path: Path) -> None:
    path = write_summary(tmp_path)
    summary = SweepSummary.read(path)
    assert summary is not None and isinstance(summary.jobs["k03"], SweepJob)
    assert summary.to_dict() == json.loads(path.read_text())
    assert summary.selected_job == "k02" and summary.dead_weight == 0.01
    assert select_model(summary, None) == "k02"
    assert select_model(summary, 3) == "k03"
    with pytest.raises(ValueError, match=r"checkpoint\.k=7: .* has K=\[1, 2, 3\]"):
        select_model(summary, 7)
    broken = json.loads(path.read_text())
    del broken["jobs"]["k01"]["val_nll"]
    path.write_text(json.dumps(broken))
    with pytest.raises(
        ValueError, match=r"n_components\.json: .*jobs\.k01.*missing fields \['val_nll'\]"
    ):
        SweepSummary.read(path)


def test_resolve_model_from_the_sweep(tmp_path: Path) -> None:
    path = write_summary(tmp_path, runs={"k02": "run-2"})
    (tmp_path / "k02").mkdir()
    (tmp_path / "k02" / "mdn.pt").write_bytes(b"x")
    ref = resolve_model({"uri": None, "k": None}, path.parent)
    assert ref == ModelRef(str(tmp_path / "k02" / "mdn.pt"), "k02", "run-2", "parent-run")
    # a missing network file: its MLflow copy with tracking, a clear error without
    with pytest.raises(FileNotFoundError, match=r"K=3 model k03: .*mdn\.pt does not exist"):
        resolve_model({"k": 3}, path.parent)
    assert resolve_model({"k": 2}, path.parent).uri.endswith("mdn.pt")


def test_resolve_model_uses_the_mlflow_copy_of_a_missing_file(tmp_path: Path, tracker) -> None:
    run_id = tracker.create_run("k02", {})
    path = write_summary(tmp_path, runs={"k02": run_id})
    ref = resolve_model({}, path.parent, client=tracker.client)
    assert ref.uri == f"runs:/{run_id}/checkpoints/mdn.pt" and ref.job == "k02"


def test_resolve_model_without_a_sweep(tmp_path: Path, tracker) -> None:
    absent = tmp_path / "nothing"
    with pytest.raises(FileNotFoundError, match=r"no summary of that sweep at .*tracking is off"):
        resolve_model({"registry": "tdcr-mdn"}, absent)
    ref = resolve_model({"registry": "tdcr-mdn"}, absent, client=tracker.client)
    assert ref.uri == "models:/tdcr-mdn/latest" and ref.source == "registry"
    with pytest.raises(FileNotFoundError, match="no summary of that sweep"):
        resolve_model({"registry": None}, absent, client=tracker.client)
    with pytest.raises(ValueError, match=r"checkpoint\.k=2 and checkpoint\.uri"):
        resolve_model({"uri": "x.pt", "k": 2}, absent)
    with pytest.raises(ValueError, match=r"checkpoint: unknown keys \['kk'\]"):
        resolve_model({"kk": 2}, absent)


def test_checkpoint_sweep_names_the_summary_read(tmp_path: Path) -> None:
    path = write_summary(tmp_path)
    for job in ("k02", "k03"):
        (tmp_path / job).mkdir()
        (tmp_path / job / "mdn.pt").write_bytes(b"x")
    other = SweepSummary.read(path)
    assert other is not None
    other.sweep, other.selection = "smoke", {**other.selection, "job": "k03"}
    other.write(sweep_summary_path(path.parent, "smoke"))
    assert sweep_summary_path(path.parent, "smoke") == path.parent / "smoke.json"
    assert resolve_model({}, path.parent).job == "k02"  # the default: checkpoint.sweep=n_components
    assert resolve_model({"sweep": "smoke"}, path.parent).job == "k03"
    with pytest.raises(ValueError, match=r"checkpoint\.sweep='\.\./x': not allowed as a name"):
        resolve_model({"sweep": "../x"}, path.parent)


def test_a_missing_sweep_names_the_sweep_and_the_command_that_makes_it(tmp_path: Path) -> None:
    path = write_summary(tmp_path)
    with pytest.raises(FileNotFoundError) as err:
        resolve_model({"sweep": "wide"}, path.parent)
    message = str(err.value)
    assert "checkpoint.sweep='wide'" in message and str(path.parent / "wide.json") in message
    assert "`tdcr-train -m sweep=wide`" in message and "sweep_name=wide" in message
    assert "['n_components']" in message  # the summaries that are there


def test_a_given_checkpoint_is_linked_to_its_runs(tmp_path: Path, tracker) -> None:
    path = write_summary(tmp_path)
    job_dir = tmp_path / "elsewhere" / "k05"
    (job_dir / "checkpoints").mkdir(parents=True)
    parent = tracker.create_run("sweep", {})
    child = tracker.create_run("k05", {}, parent_id=parent)
    JobState(key="x", job="k05", run_id=child, parent_key="other").write(job_dir / "state.json")
    ref = resolve_model({"uri": str(job_dir / "checkpoints" / "best.ckpt")}, path.parent)
    assert (ref.run_id, ref.parent_run_id, ref.job) == (child, None, None)
    ref = resolve_model({"uri": str(job_dir / "mdn.pt")}, path.parent, client=tracker.client)
    assert (ref.run_id, ref.parent_run_id) == (child, parent)
    assert tracker.tags(child)[T.MLFLOW_PARENT] == parent
    # a job of the summary's own sweep takes the summary's parent
    JobState(key="x", job="k05", run_id=child, parent_key="pk").write(job_dir / "state.json")
    assert (
        resolve_model({"uri": str(job_dir / "mdn.pt")}, path.parent).parent_run_id == "parent-run"
    )


def test_a_job_history_is_checked_point_by_point(tmp_path):
    file = tmp_path / "history.json"
    JobHistory(run_id="r1", metrics={"val/nll": [[0, -1.5, 1000], [1, -2.0, 2000]]}).write(file)
    assert JobHistory.read(file).metrics["val/nll"][1] == [1.0, -2.0, 2000.0]
    assert JobHistory.read(tmp_path / "none.json") is None
    file.write_text('{"run_id": "r1", "metrics": {"val/nll": [[0, -1.5]]}}')
    with pytest.raises(ValueError, match=r"metrics\.val/nll: .*\[step, value, timestamp\]"):
        JobHistory.read(file)
