"""Full disks and shared folders while simulating (issue 11): a write that does not fit names
the file and says the disk is full, leaves no temporary file, and a rerun resumes; two runs
of the same data set never write it together."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from tdcr_mdn.cli import simulate
from tdcr_mdn.data import load_split
from tdcr_mdn.io import (
    BusyError,
    DiskFullError,
    atomic_save_npy,
    atomic_savefig,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    exclusive,
)
from tests.helpers.configs import compose_config
from tests.helpers.paths import REPO_ROOT


def _fill(folder: Path, leave: int) -> Path:
    """A file that takes all but about ``leave`` bytes of the disk holding ``folder``."""
    filler = folder / "filler.bin"
    size = max(0, os.statvfs(folder).f_bavail * os.statvfs(folder).f_frsize - leave)
    with open(filler, "wb") as f:
        f.write(b"\0" * size)
    return filler


def _all_files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def _simulate_cfg(root: Path, data_dir: Path, *overrides: str):
    return compose_config(
        "simulate",
        "data=nano",
        f"paths.root_dir={root}",
        f"paths.data_dir={data_dir}",
        "progress=false",
        "tracking.enabled=false",
        *overrides,
    )


def test_every_atomic_writer_names_the_file_on_a_full_disk(
    small_disk: Callable[[int], Path],
) -> None:
    disk = small_disk(256 * 1024)
    _fill(disk, 8 * 1024)
    fig, ax = plt.subplots()
    ax.imshow(np.random.default_rng(0).random((300, 300)))
    writers = {
        "a.json": lambda p: atomic_write_json(p, {"x": "y" * 100_000}),
        "a.txt": lambda p: atomic_write_text(p, "z" * 100_000),
        "a.bin": lambda p: atomic_write_bytes(p, b"\1" * 100_000),
        "a.npy": lambda p: atomic_save_npy(p, np.ones(100_000)),  # numpy's "requested and written"
        "a.png": lambda p: atomic_savefig(fig, p, dpi=200),
    }
    before = _all_files(disk)
    for name, write in writers.items():
        path = disk / "out" / name
        with pytest.raises(DiskFullError) as err:
            write(path)
        assert err.value.errno == errno.ENOSPC and err.value.path == path
        assert str(path) in str(err.value) and "disk" in str(err.value) and "full" in str(err.value)
        assert not path.exists()
        assert _all_files(disk) == before, f"{name}: a temporary file was left behind"
    plt.close(fig)


def test_disk_full_while_simulating_names_the_file_and_a_rerun_resumes(
    small_disk: Callable[[int], Path], tmp_path: Path
) -> None:
    """The data set folder is on a nearly full disk: tdcr-simulate fails naming the file, the
    full disk and that a rerun resumes; nothing half-written is left; once space is freed the
    same command finishes from the cached shards (not simulated again)."""
    disk = small_disk(2 * 1024 * 1024)
    filler = _fill(disk, 96 * 1024)  # the nano data set takes about 450 kB
    cfg = _simulate_cfg(tmp_path, disk / "data")
    with pytest.raises(OSError) as err:
        simulate.run(cfg)
    message = str(err.value)
    assert err.value.errno == errno.ENOSPC, message
    assert str(disk / "data" / "nano") in message and "full" in message
    assert "a rerun resumes" in message
    assert "requested and" in message or "No space left" in message  # the cause, kept
    assert _all_files(disk) == ["data/nano.lock", "filler.bin"], "half-written files left"
    assert not [p for p in disk.rglob("*") if p.name.endswith(".tmp")]

    shards = sorted((tmp_path / ".cache").rglob("*.npz"))
    assert shards, "the finished shards must be kept for the rerun"
    stamps = {p: p.stat().st_mtime_ns for p in shards}
    filler.unlink()  # space freed
    summary = simulate.run(cfg)
    assert not summary["reused"]
    assert {p: p.stat().st_mtime_ns for p in shards} == stamps  # resumed, not recomputed
    train = load_split(disk / "data" / "nano" / "train")
    test = load_split(disk / "data" / "nano" / "test")
    assert (train.n_configs, test.n_configs) == (6, 2)


# one tdcr-simulate run that starts when the parent says go; prints whether it reused the data
SIMULATE_WHEN_TOLD = textwrap.dedent(
    """
    import json, sys, time
    from pathlib import Path
    import tdcr_mdn.cli.schemas
    from tdcr_mdn.cli import simulate
    from tests.helpers.configs import compose_config
    root, data_dir, ready, go = sys.argv[1:5]
    cfg = compose_config("simulate", "data=nano", f"paths.root_dir={root}",
                         f"paths.data_dir={data_dir}", "progress=false", "tracking.enabled=false")
    from tdcr_mdn.sim import protocol
    generate = protocol._generate
    def slow_generate(*args, **kwargs):  # hold the lock long enough for the other to meet it
        time.sleep(2.0)                  # (nano data is generated in well under a second)
        return generate(*args, **kwargs)
    protocol._generate = slow_generate
    Path(ready).touch()
    while not Path(go).exists():
        time.sleep(0.005)
    summary = simulate.run(cfg)
    print("SUMMARY", json.dumps({"reused": summary["reused"], "sha": summary["data_sha256"]}))
    """
)


@pytest.mark.slow  # two processes import the whole simulate stack: about a minute
def test_two_simulate_runs_of_one_data_set_never_write_it_together(tmp_path: Path) -> None:
    """Both start at the same moment: one generates, the other waits (saying for which
    process) and then reuses the finished data set; both succeed with the same data."""
    go = tmp_path / "go"
    jobs = []
    for j in range(2):
        ready = tmp_path / f"ready{j}"
        args = [sys.executable, "-c", SIMULATE_WHEN_TOLD, str(tmp_path / f"root{j}")]
        proc = subprocess.Popen(
            [*args, str(tmp_path / "data"), str(ready), str(go)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(REPO_ROOT), "MPLBACKEND": "Agg"},
            cwd=tmp_path,
        )
        jobs.append((proc, ready))
    deadline = time.monotonic() + 180
    while not all(ready.exists() for _, ready in jobs) and time.monotonic() < deadline:
        time.sleep(0.02)
    go.touch()
    outcomes = [proc.communicate(timeout=300) for proc, _ in jobs]
    summaries = []
    for (proc, _), (out, err) in zip(jobs, outcomes, strict=True):
        assert proc.returncode == 0, err[-3000:]
        line = next(x for x in out.splitlines() if x.startswith("SUMMARY "))
        summaries.append(json.loads(line.removeprefix("SUMMARY ")))
    assert sorted(s["reused"] for s in summaries) == [False, True], summaries
    assert summaries[0]["sha"] == summaries[1]["sha"]
    waited = [err for _, err in outcomes if "in use by process" in err]
    assert len(waited) == 1 and str(tmp_path / "data" / "nano") in waited[0]


def test_exclusive_refuses_naming_the_holder_or_waits(tmp_path: Path) -> None:
    lock = tmp_path / "job.lock"
    with subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from tdcr_mdn.io import exclusive\n"
            f"with exclusive({str(lock)!r}, 'job'):\n"
            "    print('held', flush=True); time.sleep(float(sys.argv[1]))",
            "3",
        ],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
    ) as holder:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(BusyError, match=f"job is in use by process {holder.pid}") as err:
            with exclusive(lock, "job"):
                pass
        assert str(lock) in str(err.value)
        told: list[str] = []
        with exclusive(lock, "job", wait=True, on_wait=told.append):
            assert lock.read_text() == str(os.getpid())  # the holder's pid, for the next one
        assert len(told) == 1 and str(holder.pid) in told[0]
