"""The MDN as an MLflow model: logged, registered, loaded back from every kind of reference."""

from __future__ import annotations

from pathlib import Path

import mlflow
import numpy as np
import pytest
import torch

from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.registry import (
    is_mlflow_uri,
    load_network,
    log_network,
    model_run_of_uri,
    register_from_run,
    register_network,
)


def same_prediction(a, b) -> bool:
    d = torch.tensor([[0.001, 0.002, -0.001, 0.003]])
    x, y = a.predict(d).to_numpy(), b.predict(d).to_numpy()
    return all(np.allclose(x[k], y[k]) for k in ("weights", "means", "precision_factors"))


def test_files_load_and_uris_are_told_apart(tmp_path: Path, network) -> None:
    file = network.save(tmp_path / "mdn.pt")
    assert same_prediction(load_network(file), network)
    assert is_mlflow_uri("models:/x/1") and is_mlflow_uri("runs:/abc/m")
    assert not is_mlflow_uri(file)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_network(tmp_path / "absent.pt")


def test_register_and_load_by_registry_run_and_artifact(tmp_path: Path, tracker, network) -> None:
    parent = tracker.create_run("sweep", {T.STAGE: "train-sweep"})
    child = tracker.create_run("k02", {}, parent_id=parent)
    tracker.set_tags(parent, {T.SELECTED_JOB: "k02"})
    name = f"tdcr-mdn-{tracker.experiment_id}"
    version = register_network(
        tracker.client, network, run_id=parent, name=name, version_tags={"n_components": "2"}
    )
    assert mlflow.active_run() is None
    assert tracker.client.get_model_version(name, version).tags["n_components"] == "2"
    assert same_prediction(load_network(f"models:/{name}/{version}"), network)
    # the model's own run is the selected child of the parent that registered it
    assert model_run_of_uri(tracker.client, f"models:/{name}/{version}") == (child, parent)
    assert model_run_of_uri(tracker.client, f"runs:/{child}/checkpoints/mdn.pt") == (child, parent)

    file = network.save(tmp_path / "mdn.pt")
    tracker.log_artifacts(child, [(file, "checkpoints")])
    assert same_prediction(load_network(f"runs:/{child}/checkpoints/mdn.pt"), network)
    with pytest.raises(ValueError, match="cannot load an MDN"):
        load_network(f"runs:/{child}/checkpoints/absent.pt")


# The venv's python, with every path to this source tree taken off sys.path (PYTHONPATH, the
# editable install's .pth entry), in another folder: only the model's code_paths can hold
# tdcr_mdn. It loads the model, predicts, and prints where tdcr_mdn came from.
FRESH_LOAD = """
import importlib.util, json, sys
source = {source!r}
sys.path[:] = [p for p in sys.path if p and not any(p.startswith(s) for s in source)]
assert importlib.util.find_spec("tdcr_mdn") is None, "tdcr_mdn is importable before loading"
import mlflow, numpy as np
model = mlflow.pyfunc.load_model({uri!r})
out = model.predict(np.zeros((2, 4), dtype=np.float32))
import tdcr_mdn
shapes = {{k: list(v.shape) for k, v in out.items()}}
print(json.dumps({{"file": tdcr_mdn.__file__, "shapes": shapes}}))
"""


@pytest.mark.slow
def test_logged_model_loads_without_the_source_tree(tmp_path: Path, tracker, network) -> None:
    import json
    import os
    import site
    import subprocess
    import sys

    import tdcr_mdn

    run_id = tracker.create_run("k02", {})
    info = log_network(network, run_id=run_id)
    local = Path(mlflow.artifacts.download_artifacts(info.model_uri, dst_path=str(tmp_path)))
    assert (local / "code" / "tdcr_mdn" / "tracking" / "registry.py").is_file()
    assert not list((local / "code").rglob("__pycache__"))
    requirements = (local / "requirements.txt").read_text().split()
    assert any(r.startswith("torch==") for r in requirements)
    assert any(r.startswith("omegaconf==") for r in requirements)  # what tdcr_mdn imports
    # the source tree this test runs from and the one the editable install points at
    pth = [f for p in site.getsitepackages() for f in Path(p).glob("__editable__*tdcr_mdn*.pth")]
    editable = [line.strip() for f in pth for line in f.read_text().splitlines()]
    editable = [line for line in editable if line and not line.startswith("import")]
    source = sorted({str(Path(tdcr_mdn.__file__).parents[1]), *editable})
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MLFLOW_TRACKING_URI"] = tracker.uri
    script = FRESH_LOAD.format(source=source, uri=f"runs:/{run_id}/model")
    done = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    assert not any(loaded["file"].startswith(s) for s in source), loaded["file"]
    assert loaded["shapes"] == {
        "weights": [2, 2],
        "means": [2, 2, 3],
        "precision_factors": [2, 2, 3, 3],
    }


def test_register_from_a_finished_run_keeps_its_times(tracker, network) -> None:
    run_id = tracker.create_run("k02", {}, start_time=1_000)
    tracker.finish(run_id, end_time=2_000)
    name = f"tdcr-mdn-child-{tracker.experiment_id}"
    version = register_from_run(
        tracker.client,
        network,
        run_id=run_id,
        name=name,
        alias="champion",
        model_description="the model",
        version_description="this version",
    )
    info = tracker.client.get_run(run_id).info
    assert (info.status, info.start_time, info.end_time) == ("FINISHED", 1_000, 2_000)
    mv = tracker.client.get_model_version_by_alias(name, "champion")
    assert (str(mv.version), mv.run_id, mv.description) == (version, run_id, "this version")
    assert tracker.client.get_registered_model(name).description == "the model"
    assert same_prediction(load_network(f"models:/{name}@champion"), network)
