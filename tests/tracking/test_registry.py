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
    model_run_of_uri,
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
