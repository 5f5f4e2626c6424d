"""The MLflow store and servers: fresh stores shared by jobs started together, servers that
do not answer, and models that are missing or damaged (issue 11)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import torch

from tdcr_mdn.io import file_lock
from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.tracking.registry import load_network, register_network
from tdcr_mdn.tracking.runs import Tracker, store_lock
from tests.helpers.paths import REPO_ROOT

# a job that opens a tracker on a store once the parent says go (so that both jobs of a pair
# reach MLflow's first touch of the store at the same moment), printing the experiment id
CONNECT_WHEN_TOLD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from tdcr_mdn.tracking.runs import Tracker, store_lock
    uri, artifacts, ready, go = sys.argv[1:5]
    Path(ready).touch()
    while not Path(go).exists():
        time.sleep(0.005)
    tracker = Tracker.connect(uri, "race", artifacts)
    run_id = tracker.create_run("job", {"tdcr.stage": "test"})
    tracker.log_metrics(run_id, {"x": 1.0})
    tracker.finish(run_id)
    print("EXPERIMENT", tracker.experiment_id)
    """
)

# a job on a tracking server where nothing listens: how long the first touch (Tracker.connect)
# and a later request of a client whose server went away (get_run) take to fail
UNREACHABLE = textwrap.dedent(
    """
    import json, sys, time
    from tdcr_mdn.tracking.runs import Tracker, store_lock
    from mlflow.tracking import MlflowClient
    uri = sys.argv[1]
    out = {}
    t0 = time.monotonic()
    try:
        Tracker.connect(uri, "unreachable")
    except Exception as err:
        out["connect"] = [type(err).__name__, str(err), time.monotonic() - t0]
    t0 = time.monotonic()
    try:
        MlflowClient(uri).get_run("0" * 32)
    except Exception as err:
        out["mid_run"] = [type(err).__name__, str(err)[:300], time.monotonic() - t0]
    print("RESULT", json.dumps(out))
    """
)


def _child_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MLFLOW_")}
    env.update(MLFLOW_DISABLE_TELEMETRY="true", PYTHONPATH=str(REPO_ROOT), **extra)
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow  # six processes import MLflow and migrate three stores: about a minute
def test_jobs_started_together_on_a_fresh_sqlite_store_both_succeed(tmp_path: Path) -> None:
    """Two processes touch the same fresh SQLite store at once, three times over: MLflow's
    migration runs once (under the store's lock file) and both jobs log into one experiment."""
    pairs = []
    for attempt in range(3):
        root = tmp_path / f"store{attempt}"
        root.mkdir()
        uri, go = f"sqlite:///{root / 'mlflow.db'}", root / "go"
        jobs = []
        for j in range(2):
            ready = root / f"ready{j}"
            args = [sys.executable, "-c", CONNECT_WHEN_TOLD, uri, str(root / "art"), str(ready)]
            proc = subprocess.Popen(
                [*args, str(go)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=_child_env(),
                cwd=tmp_path,
            )
            jobs.append((proc, ready))
        pairs.append((root, go, jobs))
    for root, go, jobs in pairs:  # all six import at once; each pair is released together
        deadline = time.monotonic() + 120
        while not all(ready.exists() for _, ready in jobs) and time.monotonic() < deadline:
            time.sleep(0.02)
        go.touch()
        outcomes = [proc.communicate(timeout=180) for proc, _ in jobs]
        for (proc, _), (_out, err) in zip(jobs, outcomes, strict=True):
            assert proc.returncode == 0, f"{root}: a job failed on the fresh store:\n{err[-3000:]}"
        ids = {
            line.split()[1]
            for out, _ in outcomes
            for line in out.splitlines()
            if "EXPERIMENT" in line
        }
        assert len(ids) == 1, f"{root}: the jobs made different experiments {ids}"
        assert (root / "mlflow.db.lock").is_file()


def test_a_fresh_sqlite_store_is_created_only_under_its_lock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """While another job holds ``<db>.lock`` (here: another open file of this process, which
    flock treats alike), connecting waits and leaves the store alone; then it creates it."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)  # a tracker before set it
    db = tmp_path / "mlflow.db"
    box: dict[str, object] = {}

    def connect() -> None:
        try:
            box["tracker"] = Tracker.connect(f"sqlite:///{db}", "locked", str(tmp_path / "art"))
        except Exception as err:  # reported by the assertion below
            box["error"] = err

    with file_lock(store_lock(f"sqlite:///{db}")):
        worker = threading.Thread(target=connect)
        worker.start()
        worker.join(timeout=3)
        assert worker.is_alive(), box  # waits for the lock
        assert not db.exists() or db.stat().st_size == 0  # and has not begun the migration
    worker.join(timeout=120)
    assert "error" not in box and isinstance(box["tracker"], Tracker)
    assert db.stat().st_size > 0


def test_unreachable_server_fails_in_seconds_naming_the_uri_and_the_way_out() -> None:
    """Nothing listens on the port: the first touch fails within seconds (not after minutes of
    retries) naming the URI and how to use the local store; a client whose server went away
    mid-run gives up within seconds too (MLflow's retry defaults are lowered)."""
    uri = f"http://127.0.0.1:{_free_port()}"
    done = subprocess.run(
        [sys.executable, "-c", UNREACHABLE, uri],
        capture_output=True,
        text=True,
        timeout=120,
        env=_child_env(),
        check=False,
    )
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, done.stderr[-3000:]
    result = json.loads(lines[0].removeprefix("RESULT "))
    kind, message, seconds = result["connect"]
    assert kind == "ConnectionError" and seconds < 15
    assert uri in message and "tracking.uri=sqlite:///" in message
    assert "tracking.enabled=false" in message
    assert result["mid_run"][2] < 30, result["mid_run"]


def test_unreachable_server_from_the_environment_says_to_unset_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    uri = f"http://127.0.0.1:{_free_port()}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    with pytest.raises(ConnectionError, match="unset MLFLOW_TRACKING_URI") as err:
        Tracker.connect("sqlite:///never-used.db", "unreachable")
    assert uri in str(err.value)
    assert not Path("never-used.db").exists()


def test_retry_defaults_are_sane_and_the_users_values_win() -> None:
    probe = (
        "import tdcr_mdn.tracking, mlflow.environment_variables as E; "
        "print(E.MLFLOW_HTTP_REQUEST_MAX_RETRIES.get(), E.MLFLOW_HTTP_REQUEST_TIMEOUT.get())"
    )
    ours = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, env=_child_env(), check=True
    )
    retries, timeout = map(int, ours.stdout.split())
    assert retries <= 3 and timeout <= 30
    theirs = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        env=_child_env(MLFLOW_HTTP_REQUEST_MAX_RETRIES="9", MLFLOW_HTTP_REQUEST_TIMEOUT="99"),
        check=True,
    )
    assert theirs.stdout.split() == ["9", "99"]


@pytest.fixture
def network() -> MixtureDensityNetwork:
    torch.manual_seed(0)
    return MixtureDensityNetwork(n_tendons=4, n_components=2, width=8, depth=1).eval()


def test_missing_and_corrupt_model_files_name_the_file_cause_and_fix(
    tmp_path: Path, network: MixtureDensityNetwork
) -> None:
    missing = tmp_path / "models" / "mdn.pt"
    with pytest.raises(FileNotFoundError, match="does not exist") as err:
        load_network(missing)
    assert str(missing) in str(err.value) and "tdcr-train" in str(err.value)

    good = network.save(tmp_path / "good.pt")
    for name, content in [
        ("garbage.pt", b"this is not a checkpoint\n"),
        ("truncated.pt", Path(good).read_bytes()[:200]),
    ]:
        bad = tmp_path / name
        bad.write_bytes(content)
        with pytest.raises(ValueError) as err:
            load_network(bad)
        assert str(bad) in str(err.value), err.value
    assert isinstance(load_network(good), MixtureDensityNetwork)


def test_unknown_registered_model_version_names_the_versions_that_exist(
    mlflow_uri: str, tmp_path: Path, network: MixtureDensityNetwork
) -> None:
    tracker = Tracker.connect(mlflow_uri, "registry-reliability", str(tmp_path / "artifacts"))
    run_id = tracker.create_run("model", {"tdcr.stage": "test"})
    name = f"tdcr-reliability-{tmp_path.name[-12:]}".replace("_", "-")
    assert register_network(tracker.client, network, run_id=run_id, name=name) == "1"
    assert isinstance(load_network(f"models:/{name}/1"), MixtureDensityNetwork)

    with pytest.raises(ValueError, match=r"has no version 7; its versions are \[1\]") as err:
        load_network(f"models:/{name}/7")
    assert name in str(err.value)
    with pytest.raises(ValueError, match="has no alias 'champion'"):
        load_network(f"models:/{name}@champion")
    with pytest.raises(ValueError, match="no model 'no-such-model'") as err:
        load_network("models:/no-such-model/1")
    assert name in str(err.value)  # the models the registry does hold
    with pytest.raises(ValueError, match="0123456789abcdef") as err:
        load_network("runs:/0123456789abcdef0123456789abcdef/model")
    assert mlflow_uri.removeprefix("sqlite:///") in str(err.value)
