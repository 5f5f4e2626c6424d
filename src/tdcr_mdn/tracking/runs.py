"""MLflow set-up shared by every entry point (library code never touches the tracker).

The embedded default store is an SQLite file in the project with an explicit
artifact folder (MLflow 3 refuses the old ``./mlruns`` file store);
``MLFLOW_TRACKING_URI`` in the environment points every stage at a server instead.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")


def resolve_tracking_uri(tracking_uri: str | None) -> str:
    """Return the tracking URI to use: the environment variable wins over the config."""
    env = os.environ.get("MLFLOW_TRACKING_URI")
    if env:
        return env
    if not tracking_uri:
        raise ValueError("tracking.uri is empty: give an sqlite:///<file> URI or a server URL")
    if tracking_uri.startswith("sqlite:///"):
        db = Path(tracking_uri.removeprefix("sqlite:///"))
        db.parent.mkdir(parents=True, exist_ok=True)
        return "sqlite:///" + str(db.resolve())
    return tracking_uri


def setup_mlflow(tracking_uri: str | None, experiment: str, artifact_location: str | None) -> str:
    """Point MLflow at the store and make sure ``experiment`` exists; return its id.

    ``artifact_location`` is used only when the experiment is created (a local
    folder is made absolute), which keeps artifacts out of the working directory.
    """
    import mlflow

    uri = resolve_tracking_uri(tracking_uri)
    mlflow.set_tracking_uri(uri)
    os.environ["MLFLOW_TRACKING_URI"] = uri  # Lightning's MLFlowLogger reads it
    exp = mlflow.get_experiment_by_name(experiment)
    if exp is None:
        location = None
        if artifact_location:
            if "://" in artifact_location:
                location = artifact_location
            else:
                folder = Path(artifact_location).resolve()
                folder.mkdir(parents=True, exist_ok=True)
                location = folder.as_uri()
        exp_id = mlflow.create_experiment(experiment, artifact_location=location)
    else:
        exp_id = exp.experiment_id
    mlflow.set_experiment(experiment_id=exp_id)
    return exp_id
