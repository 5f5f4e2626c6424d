"""Two runs of one stage on the same outputs never write them together (issue 11).

``tdcr-plan``, ``tdcr-risk``, ``tdcr-evaluate`` and ``tdcr-train-risk`` hold
``<output>.lock`` (``tdcr_mdn.cli.one_run_at_a_time``) for the whole run: the second run
waits, saying which process it waits for. (``tdcr-simulate`` and ``tdcr-train`` hold their
data set's and job's locks: ``test_tracking.py``, ``test_training.py``.)
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tdcr_mdn.cli import evaluate, one_run_at_a_time, plan, risk, train_risk
from tests.helpers.configs import compose_config

HOLD = textwrap.dedent(
    """
    import sys, time
    from tdcr_mdn.cli import one_run_at_a_time
    with one_run_at_a_time(sys.argv[1], "tdcr-plan"):
        print("holding", flush=True)
        time.sleep(float(sys.argv[2]))
    """
)


def test_a_second_run_waits_for_the_first_and_names_it(tmp_path: Path) -> None:
    out = tmp_path / "reports" / "plan"
    with subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out), "3"], stdout=subprocess.PIPE, text=True
    ) as first:
        assert first.stdout is not None and first.stdout.readline().strip() == "holding"
        t0 = time.perf_counter()
        second = subprocess.run(
            [sys.executable, "-c", HOLD, str(out), "0"],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
        waited = time.perf_counter() - t0
        first.wait(timeout=60)
    assert first.returncode == 0
    assert f"in use by process {first.pid}" in second.stderr, second.stderr
    assert "tdcr-plan output" in second.stderr and "waiting for it to finish" in second.stderr
    assert waited > 1.0  # it did wait (the first held the lock for 3 s)


def test_the_lock_is_held_in_the_same_process_only_once(tmp_path: Path) -> None:
    # a lock that dies with its holder: after the block, a new run takes it at once
    with one_run_at_a_time(tmp_path / "out", "tdcr-risk"):
        assert (tmp_path / "out.lock").is_file()
    with one_run_at_a_time(tmp_path / "out", "tdcr-risk"):
        pass


class _Taken(Exception):
    pass


@pytest.mark.parametrize(
    ("module", "config", "output"),
    [
        (plan, "plan", lambda cfg: cfg.outputs.dir),
        (risk, "risk", lambda cfg: cfg.outputs.dir),
        (train_risk, "train_risk", lambda cfg: cfg.outputs.model),
        (evaluate, "evaluate", lambda cfg: Path(cfg.outputs.dir) / "eval"),
    ],
    ids=["plan", "risk", "train_risk", "evaluate"],
)
def test_each_stage_takes_its_output_lock_before_it_reads_or_writes_anything(
    module, config: str, output, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = compose_config(config, f"paths.root_dir={tmp_path}", "tracking.enabled=false")
    taken: list[tuple[str, str]] = []

    def lock(path, stage):
        taken.append((str(path), stage))
        raise _Taken

    monkeypatch.setattr(module, "one_run_at_a_time", lock)
    with pytest.raises(_Taken):
        module.run(cfg)
    assert taken == [(str(output(cfg)), f"tdcr-{config.replace('_', '-')}")]
    assert not any(tmp_path.iterdir())  # nothing was written before the lock
