"""Issue 11 for the train stage: checkpoints, resume, job records and concurrent runs.

Nothing lost (a full disk or a kill never leaves a half-written checkpoint; a resumed run
continues where its last checkpoint left off and logs every step once), nothing silently
wrong (a bad file, setting or artifact is an error naming it, the value and the fix).
"""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import threading
import time
import types
from collections.abc import Callable
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from tdcr_mdn.cli import train
from tdcr_mdn.data.toy import write_toy_dataset
from tdcr_mdn.models.module import MDNModule
from tdcr_mdn.models.torch_files import load_torch_file, save_torch_file_atomically
from tdcr_mdn.tracking.artifacts import JobResult, SweepJob, SweepSummary, resolve_model
from tdcr_mdn.training import fit
from tdcr_mdn.training.job import job_lock
from tests.helpers.configs import TINY_TRAINING, compose_config

# no early stopping: an interrupted and an uninterrupted run train the same epochs
NANO = [*TINY_TRAINING, "callbacks.early_stopping=null", "registry.enabled=false"]
FIX = "rerun with force=true"


@pytest.fixture(scope="module")
def data_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("nano-data")
    write_toy_dataset(root / "data" / "nano", n_train=24, n_test=4)
    return root


def project(data_root: Path, where: Path) -> Path:
    """A project root at ``where`` sharing the nano data (own models, own MLflow store)."""
    where.mkdir(parents=True, exist_ok=True)
    if not (where / "data").exists():
        (where / "data").symlink_to(data_root / "data")
    return where


def cfg_for(root: Path, *overrides: str) -> DictConfig:
    return compose_config(
        "train", f"paths.root_dir={root}", f"tracking.uri=sqlite:///{root}/mlflow.db", *NANO,
        *overrides,
    )  # fmt: skip


def history(root: Path, run_id: str) -> dict[str, list[tuple[int, float]]]:
    """Every metric of the run as ``[(step, value), ...]`` sorted by step."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(f"sqlite:///{root}/mlflow.db")
    keys = client.get_run(run_id).data.metrics
    return {
        k: sorted((m.step, m.value) for m in client.get_metric_history(run_id, k)) for k in keys
    }


def assert_same_steps_once_each(resumed: dict, reference: dict) -> None:
    assert sorted(resumed) == sorted(reference)
    for key, points in resumed.items():
        steps = [s for s, _ in points]
        assert len(steps) == len(set(steps)), f"{key}: a step logged twice: {points}"
        assert steps == [s for s, _ in reference[key]], key


def completed_epochs(checkpoint: Path) -> int:
    payload = load_torch_file(checkpoint, what="checkpoint", fix="-")
    return payload["loops"]["fit_loop"]["epoch_progress"]["total"]["completed"]


def unfinish(job_dir: Path) -> None:
    """Make a finished job look interrupted during training (result and fit flag gone)."""
    (job_dir / "result.json").unlink()
    state = json.loads((job_dir / "state.json").read_text())
    state.update(fit_done=False, epochs=None)
    (job_dir / "state.json").write_text(json.dumps(state))


# ---------------------------------------------------------------- 1. atomic checkpoints
def test_every_checkpoint_lightning_writes_is_atomic(data_root: Path, tmp_path: Path) -> None:
    cfg = cfg_for(project(data_root, tmp_path), "tracking.enabled=false", "logger=csv")
    plugins = fit.trainer_plugins(cfg)
    trainer = instantiate(cfg.trainer, plugins=plugins, callbacks=[])
    assert isinstance(trainer.strategy.checkpoint_io, fit.AtomicCheckpointIO)
    # a checkpoint I/O plugin of the config would undo it: refused, naming the key
    with pytest.raises(ValueError, match=r"trainer\.plugins"):
        fit.trainer_plugins(
            cfg_for(
                tmp_path,
                "+trainer.plugins=[{_target_: lightning.pytorch.plugins.TorchCheckpointIO}]",
            )
        )


def test_a_checkpoint_written_on_a_full_disk_keeps_the_last_good_one(
    small_disk: Callable[[int], Path],
) -> None:
    disk = small_disk(256 * 1024)
    path = disk / "checkpoints" / "last.ckpt"
    io = fit.AtomicCheckpointIO()
    io.save_checkpoint({"epoch": 3, "state_dict": {"w": torch.zeros(10)}}, path)
    with pytest.raises(OSError, match=rf"{path}: .*No space left on device"):
        io.save_checkpoint({"epoch": 4, "state_dict": {"w": torch.zeros(200_000)}}, path)
    # the old checkpoint is whole and no temporary file is left behind
    assert io.load_checkpoint(path)["epoch"] == 3
    assert [p.name for p in path.parent.iterdir()] == ["last.ckpt"]


def test_a_truncated_last_checkpoint_names_the_file_and_the_fix(
    data_root: Path, tmp_path: Path
) -> None:
    root = project(data_root, tmp_path)
    cfg = cfg_for(root, "tracking.enabled=false", "logger=csv", "trainer.max_epochs=2")
    train.run(cfg)
    job_dir = root / "models" / "single" / "k05"
    unfinish(job_dir)
    last = job_dir / "checkpoints" / "last.ckpt"
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    with pytest.raises(ValueError, match=rf"checkpoint {last}: .*truncated.*{FIX}"):
        train.run(cfg)


# ---------------------------------------------------------------- 2. resume, step by step
class CrashBeforeCheckpoint(pl.Callback):
    """Raises at the end of validation of ``epoch`` while ``armed``: its metrics are
    logged, its checkpoint is not written yet (Lightning runs checkpoint callbacks last).
    ``armed`` is no config value, so the crashed and the resumed job have the same key."""

    armed = True

    def __init__(self, epoch: int) -> None:
        self.epoch = epoch

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self.armed and trainer.current_epoch == self.epoch and not trainer.sanity_checking:
            raise RuntimeError("simulated crash")


def test_a_resumed_run_logs_every_step_once_in_process(
    data_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    crash = f"+callbacks.crash={{_target_: {__name__}.CrashBeforeCheckpoint, epoch: 3}}"
    epochs = ["trainer.max_epochs=6", crash]

    def run(root: Path) -> dict:
        # each project has its own store: the tracker exports the last one it opened
        monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
        return train.run(cfg_for(root, *epochs))

    monkeypatch.setattr(CrashBeforeCheckpoint, "armed", False)
    reference_root = project(data_root, tmp_path / "reference")
    reference = run(reference_root)
    root = project(data_root, tmp_path / "crashed")
    monkeypatch.setattr(CrashBeforeCheckpoint, "armed", True)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run(root)
    monkeypatch.setattr(CrashBeforeCheckpoint, "armed", False)
    last = root / "models" / "single" / "k05" / "checkpoints" / "last.ckpt"
    assert completed_epochs(last) == 3  # written every epoch, not only on a new best
    resumed = run(root)
    assert resumed["resumed_from_epoch"] == 2 and resumed["epochs"] == reference["epochs"]
    assert_same_steps_once_each(
        history(root, resumed["run_id"]), history(reference_root, reference["run_id"])
    )


def _train_process(root: Path, *overrides: str) -> subprocess.Popen:
    """``python -m tdcr_mdn.cli.train`` on the project ``root``; its output goes to
    ``root/train-<n>.log`` (a pipe nobody reads could fill and stall it)."""
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    env.update(PYTHONHASHSEED="0", MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR="false")
    args = [f"paths.root_dir={root}", f"tracking.uri=sqlite:///{root}/mlflow.db", *NANO]
    log_file = root / f"train-{len(list(root.glob('train-*.log')))}.log"
    with open(log_file, "w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tdcr_mdn.cli.train", *args, *overrides],
            stdout=out,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
    proc.log_file = log_file  # type: ignore[attr-defined]
    return proc


def _finish(proc: subprocess.Popen, timeout: float = 300) -> str:
    """Wait for ``proc``; its output."""
    proc.wait(timeout=timeout)
    return proc.log_file.read_text()  # type: ignore[attr-defined]


def _run_id(root: Path) -> str:
    return json.loads((root / "models" / "single" / "k05" / "result.json").read_text())["run_id"]


@pytest.mark.slow
def test_kill_9_mid_training_then_rerun_logs_every_step_once(
    data_root: Path, tmp_path: Path
) -> None:
    epochs = ["trainer.max_epochs=12"]
    reference_root = project(data_root, tmp_path / "reference")
    proc = _train_process(reference_root, *epochs)
    output = _finish(proc)
    assert proc.returncode == 0, output[-3000:]
    root = project(data_root, tmp_path / "killed")
    proc = _train_process(root, *epochs)
    last = root / "models" / "single" / "k05" / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < deadline:
        if last.exists() and completed_epochs(last) >= 2:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.01)
    assert proc.wait(timeout=60) == -signal.SIGKILL, "training ended before it was killed"
    killed_at = completed_epochs(last) - 1
    proc = _train_process(root, *epochs)
    output = _finish(proc)
    assert proc.returncode == 0, output[-3000:]
    assert f"resuming after epoch {killed_at}" in output
    assert_same_steps_once_each(
        history(root, _run_id(root)), history(reference_root, _run_id(reference_root))
    )


def test_the_mlflow_logger_drops_steps_its_run_already_holds(tmp_path: Path) -> None:
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(uri)
    run_id = client.create_run(client.create_experiment("e")).info.run_id
    first = fit.ResumableMLFlowLogger(tracking_uri=uri, run_id=run_id)
    for step in range(5):
        first.log_metrics({"val/nll": float(step)}, step=step)
    again = fit.ResumableMLFlowLogger(tracking_uri=uri, run_id=run_id)
    for step in range(3, 8):
        again.log_metrics({"val/nll": 10.0 + step, "lr-AdamW": 0.1}, step=step)
    points = sorted((m.step, m.value) for m in client.get_metric_history(run_id, "val/nll"))
    assert points == [
        (0, 0.0),
        (1, 1.0),
        (2, 2.0),
        (3, 3.0),
        (4, 4.0),
        (5, 15.0),
        (6, 16.0),
        (7, 17.0),
    ]
    assert len(client.get_metric_history(run_id, "lr-AdamW")) == 5


# ---------------------------------------------------------------- 3. every bad file named
def _bad_torch_files(folder: Path) -> dict[str, tuple[Path, str]]:
    good = folder / "good.ckpt"
    torch.save({"epoch": 1, "state_dict": {"w": torch.arange(1000.0)}}, good)
    data = good.read_bytes()
    flipped = bytearray(data)
    start = data.index(b"\x00\x00\x80?")  # inside the tensor's bytes (1.0 as float32)
    flipped[start : start + 8] = bytes(b ^ 0xFF for b in flipped[start : start + 8])
    files = {
        "missing": (folder / "missing.ckpt", None, "does not exist"),
        "folder": (folder / "folder.ckpt", None, "a folder"),
        "empty": (folder / "empty.ckpt", b"", "empty"),
        "text": (folder / "text.ckpt", b"epoch: 3\n", "not a torch file"),
        "truncated": (folder / "truncated.ckpt", data[: len(data) // 2], "truncated"),
        "bit-flipped": (folder / "flipped.ckpt", bytes(flipped), "CRC"),
    }
    for path, content, _ in files.values():
        if content is not None:
            path.write_bytes(content)
    (folder / "folder.ckpt").mkdir()
    out = {name: (path, cause) for name, (path, _, cause) in files.items()}
    unsafe = folder / "unsafe.ckpt"
    torch.save({"f": functools.partial(print)}, unsafe)
    out["needs weights_only=False"] = (unsafe, "only an unsafe load")
    return out


def test_every_bad_torch_file_is_named_with_its_cause_and_fix(tmp_path: Path) -> None:
    for name, (path, cause) in _bad_torch_files(tmp_path).items():
        with pytest.raises(ValueError) as err:
            load_torch_file(path, what="checkpoint", fix="rerun with force=true or delete it")
        message = str(err.value)
        assert str(path) in message and cause in message, (name, message)
        assert "force=true or delete it" in message, (name, message)
        assert "weights_only` set to `False`" not in message  # never the unsafe advice
    saved = save_torch_file_atomically({"a": torch.ones(2)}, tmp_path / "new" / "x.pt")
    assert load_torch_file(saved, what="x", fix="y")["a"].sum() == 2


def test_a_bad_best_checkpoint_is_named_when_restored(data_root: Path, tmp_path: Path) -> None:
    root = project(data_root, tmp_path)
    cfg = cfg_for(root, "tracking.enabled=false", "logger=csv", "trainer.max_epochs=1")
    train.run(cfg)
    job_dir = root / "models" / "single" / "k05"
    for content in (b"", b"not a checkpoint", b"PK\x03\x04" + b"\x00" * 50):
        unfinish(job_dir)
        state = json.loads((job_dir / "state.json").read_text())
        (job_dir / "state.json").write_text(json.dumps({**state, "fit_done": True, "epochs": 1}))
        best = job_dir / "checkpoints" / "best.ckpt"
        best.write_bytes(content)
        with pytest.raises(ValueError, match=rf"checkpoint {best}: .*{FIX}"):
            train.run(cfg)
        (job_dir / "result.json").write_text("{}")  # unfinish() removes it again


def _result(job_dir: Path, **changes) -> dict:
    record = {
        "job": "k02", "key": "key-2", "parent_key": "pk", "run_id": "run-2", "n_components": 2,
        "n_tendons": 4, "metrics": {"best/val/nll": -9.0, "test/nll": None}, "collapsed": False,
        "epochs": 3, "best_epoch": 2, "resumed_from_epoch": None, "train_seconds": 1.0,
        "model_dir": str(job_dir),
    }  # fmt: skip
    return {**record, **changes}


def test_every_job_record_names_the_file_the_field_and_the_value(tmp_path: Path) -> None:
    path = tmp_path / "result.json"
    path.write_text(json.dumps(_result(tmp_path)))
    assert JobResult.read(path).metrics["test/nll"] != JobResult.read(path).metrics["test/nll"]
    for field, value, allowed in (
        ("epochs", "three", "an integer"),
        ("n_components", 2.5, "an integer"),
        ("collapsed", "no", "true or false"),
        ("metrics", [1, 2], "an object"),
        ("train_seconds", "fast", "a number"),
    ):
        path.write_text(json.dumps(_result(tmp_path, **{field: value})))
        with pytest.raises(ValueError, match=rf"{path}: field {field}=.*allowed is {allowed}"):
            JobResult.read(path)
    summary = tmp_path / "sweep.json"
    for content in (b'{"sweep": "s", "jobs": {', b"\xff\xfe\x00garbage"):
        summary.write_bytes(content)
        with pytest.raises(ValueError, match=str(summary)):
            SweepSummary.read(summary)


# ---------------------------------------------------------------- 4. optimizer settings
@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("model.optimizer.lr=abc", r"model\.optimizer\.lr='abc': allowed is a finite number > 0"),
        ("model.optimizer.lr=-0.1", r"model\.optimizer\.lr=-0\.1: allowed is a finite number > 0"),
        ("model.optimizer.lr=inf", r"model\.optimizer\.lr=inf: allowed is a finite"),
        ("model.optimizer.weight_decay=-1", r"model\.optimizer\.weight_decay=-1: allowed .*>= 0"),
        ("+model.optimizer.betas=[0.9,1.5]", r"model\.optimizer\.betas=\[0\.9, 1\.5\]"),
        ("model.scheduler.factor=2", r"model\.scheduler\.factor=2: allowed .*< 1"),
        ("model.scheduler.patience=1.5", r"model\.scheduler\.patience=1\.5: allowed is an integer"),
    ],
)
def test_optimizer_and_scheduler_settings_are_checked(
    tmp_path: Path, override: str, message: str
) -> None:
    cfg = cfg_for(tmp_path, override)
    with pytest.raises(ValueError, match=message):
        fit.build_module(cfg, NANO_DATA)


# what build_module takes from the datamodule
NANO_DATA = types.SimpleNamespace(
    n_tendons=4, normalisation=None, robot_config=None, format_version=None
)


def test_the_default_optimizer_settings_pass(tmp_path: Path) -> None:
    module = fit.build_module(cfg_for(tmp_path), NANO_DATA)
    assert isinstance(module, MDNModule)
    module.configure_optimizers()


# ---------------------------------------------------------------- 5. artifacts match
def test_a_checkpoint_of_another_job_is_refused_naming_both(
    data_root: Path, tmp_path: Path
) -> None:
    root = project(data_root, tmp_path)
    base = ["tracking.enabled=false", "logger=csv", "trainer.max_epochs=1"]
    train.run(cfg_for(root, *base, "model.n_components=3"))
    cfg = cfg_for(root, *base, "model.n_components=2")
    train.run(cfg)
    job_dir = root / "models" / "single" / "k02"
    unfinish(job_dir)
    last = job_dir / "checkpoints" / "last.ckpt"
    last.write_bytes(
        (root / "models" / "single" / "k03" / "checkpoints" / "last.ckpt").read_bytes()
    )
    with pytest.raises(
        ValueError, match=rf"{last} does not belong to job k02.*n_components: checkpoint 3, job 2"
    ):
        train.run(cfg)


def test_a_summary_model_of_another_training_is_refused_naming_both(tmp_path: Path) -> None:
    job_dir = tmp_path / "k02"
    job_dir.mkdir()
    (job_dir / "mdn.pt").write_bytes(b"x")
    job = SweepJob(
        n_components=2, val_nll=-9.0, test_nll=-9.1, collapsed=False, epochs=3, best_epoch=2,
        mode={}, val_mode={}, mean_weights=[0.5, 0.5], model_dir=str(job_dir), run_id="run-2",
        selected=True, key="key-2",
    )  # fmt: skip
    sweeps = tmp_path / "sweeps"
    selection = {"job": "k02", "n_components": 2, "dead_weight": 0.01}
    SweepSummary("s", "pk", None, selection, {"k02": job}).write(sweeps / "s.json")
    (job_dir / "result.json").write_text(json.dumps(_result(job_dir)))
    summary = {"sweep": "s"}
    assert resolve_model(summary, sweeps).uri == str(job_dir / "mdn.pt")
    # the folder was retrained since the sweep: another run and key
    (job_dir / "result.json").write_text(json.dumps(_result(job_dir, run_id="run-9", key="k9")))
    with pytest.raises(ValueError, match=r"run_id 'run-2' in the summary, 'run-9' in .*result"):
        resolve_model(summary, sweeps)


# ---------------------------------------------------------------- 6. one job, one process
def test_a_second_run_of_the_same_job_waits_for_the_first(data_root: Path, tmp_path: Path) -> None:
    root = project(data_root, tmp_path)
    cfg = cfg_for(root, "tracking.enabled=false", "logger=csv", "trainer.max_epochs=1")
    folder = root / "models" / "single" / "k05"
    results: list = []
    with job_lock(folder):  # another process trains this job
        worker = threading.Thread(target=lambda: results.append(train.run(cfg)))
        worker.start()
        worker.join(timeout=3)
        assert worker.is_alive() and not (folder / "state.json").exists()
    worker.join(timeout=120)
    assert not worker.is_alive() and not results[0]["skipped"]


@pytest.mark.slow
def test_two_processes_of_the_same_job_share_no_folder_or_run(
    data_root: Path, tmp_path: Path
) -> None:
    root = project(data_root, tmp_path)
    # one store first (two processes creating a new SQLite store at once is another matter)
    from tdcr_mdn.tracking.runs import Tracker

    Tracker.from_config(cfg_for(root).tracking)
    procs = [_train_process(root, "trainer.max_epochs=4") for _ in range(2)]
    outputs = [_finish(p) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs[0][-2000:] + outputs[1][-2000:]
    assert sum("already finished: skipping" in out for out in outputs) == 1
    points = history(root, _run_id(root))["val/nll"]
    assert len(points) == 4 and len({s for s, _ in points}) == 4
