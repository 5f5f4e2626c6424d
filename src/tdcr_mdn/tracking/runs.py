"""MLflow runs: one client set-up, find-or-create by tags, chunked logging, one flatten.

The embedded default store is an SQLite file in the project with an explicit artifact
folder (MLflow 3 refuses the old ``./mlruns`` file store); ``MLFLOW_TRACKING_URI`` in the
environment points every stage at a server instead. Every stage talks to MLflow through a
:class:`Tracker` (``Tracker.from_config(cfg.tracking)``); library code below this layer
never touches the tracker.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from tdcr_mdn.io import file_lock
from tdcr_mdn.tracking import tags as T

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")

PARAM_CHUNK = 100  # MLflow's limit of params per log_batch
METRIC_CHUNK = 500
PARAM_LENGTH = 6000  # MLflow's limit of a param value
TAG_LENGTH = 5000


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


# ---------------------------------------------------------------------- flattening
def flatten(tree: Any, *, sep: str = ".", prefix: str = "") -> dict[str, Any]:
    """Leaves of nested mappings as ``{"a<sep>b": leaf}``.

    Lists that hold a mapping are entered with their index as key (``tendons.0.offset``);
    other lists and tuples are leaves (``levels: [0.1, 0.2]``).
    """
    if isinstance(tree, Mapping):
        items: Iterable[tuple[Any, Any]] = tree.items()
    elif isinstance(tree, list | tuple) and any(isinstance(v, Mapping) for v in tree):
        items = enumerate(tree)
    else:
        return {prefix: tree} if prefix else {"": tree}
    out: dict[str, Any] = {}
    for key, value in items:
        out.update(flatten(value, sep=sep, prefix=f"{prefix}{sep}{key}" if prefix else str(key)))
    return out


def params_of(tree: Any) -> dict[str, str]:
    """MLflow params of a nested config: dotted keys, lists as JSON, everything else ``str``."""
    return {
        key: json.dumps(value) if isinstance(value, list | tuple) else str(value)
        for key, value in flatten(tree).items()
    }


def _finite_number(value: Any) -> bool:
    return isinstance(value, int | float) and math.isfinite(float(value))


def metrics_of(tree: Any, prefix: str) -> dict[str, float]:
    """MLflow metrics of a nested summary: ``{prefix/a/b: value}`` for its finite numbers
    (booleans as 0/1); strings, lists and None are left out."""
    return {
        f"{prefix}/{key}": float(value)
        for key, value in flatten(tree, sep="/").items()
        if _finite_number(value)
    }


def record_metrics(records: Sequence[Mapping[str, Any]], prefix: str) -> dict[str, float]:
    """Benchmark-style records as ``{prefix/<string fields>/b<batch>/<numeric field>}``.

    A record's string values (and its ``batch``) identify it; its other finite numbers
    are the metrics (booleans left out).
    """
    out: dict[str, float] = {}
    for record in records:
        ids = [str(v) for v in record.values() if isinstance(v, str)]
        if "batch" in record:
            ids.append(f"b{record['batch']}")
        head = "/".join([prefix, *ids])
        for key, value in record.items():
            if key != "batch" and not isinstance(value, bool) and _finite_number(value):
                out[f"{head}/{key}"] = float(value)
    return out


def config_dict(cfg: Any) -> dict[str, Any]:
    """A composed config as a plain dict (resolved, without ``hydra``) for ``config.yaml``."""
    from omegaconf import OmegaConf

    plain = OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg)
    assert isinstance(plain, dict)
    plain.pop("hydra", None)
    return plain


# ---------------------------------------------------------------------- the tracker
def _tag_filter(tags: Mapping[str, str]) -> str:
    for key, value in tags.items():
        if "'" in str(value):
            raise ValueError(f"tag {key}={value!r}: a run tag used as a key may not contain '")
    return " and ".join(f"tags.`{k}` = '{v}'" for k, v in tags.items())


class Tracker:
    """An MLflow client bound to one experiment of one store.

    Args:
        client: an ``MlflowClient`` of the store.
        experiment_id: the experiment every run goes to.
    """

    def __init__(self, client: Any, experiment_id: str) -> None:
        self.client = client
        self.experiment_id = experiment_id

    @classmethod
    def connect(
        cls, uri: str | None, experiment: str, artifact_location: str | None = None
    ) -> Tracker:
        """Set MLflow up for ``uri`` (``MLFLOW_TRACKING_URI`` wins) and ``experiment``."""
        from mlflow.tracking import MlflowClient

        experiment_id = setup_mlflow(uri, experiment, artifact_location)
        return cls(MlflowClient(), experiment_id)

    @classmethod
    def from_config(cls, tracking: Mapping[str, Any]) -> Tracker | None:
        """The tracker of a ``tracking:`` block (``conf/tracking/``); None when disabled."""
        if not tracking.get("enabled", True):
            return None
        return cls.connect(
            tracking.get("uri"), str(tracking["experiment"]), tracking.get("artifact_location")
        )

    # ------------------------------------------------------------------ finding runs
    def find_runs(
        self, tags: Mapping[str, str], *, parent_id: str | None = None, top_level: bool = False
    ) -> list[Any]:
        """Runs carrying every tag in ``tags``, newest first.

        ``parent_id`` keeps the children of that run; ``top_level`` keeps runs without parent.
        """
        wanted = dict(tags)
        if parent_id is not None:
            wanted[T.MLFLOW_PARENT] = parent_id
        runs = self.client.search_runs(
            [self.experiment_id],
            filter_string=_tag_filter(wanted),
            order_by=["attributes.start_time DESC"],
        )
        if top_level:
            runs = [r for r in runs if T.MLFLOW_PARENT not in r.data.tags]
        return runs

    def find_run(self, tags: Mapping[str, str], **kwargs: Any) -> Any | None:
        """The newest run carrying ``tags`` (see :meth:`find_runs`), or None."""
        runs = self.find_runs(tags, **kwargs)
        return runs[0] if runs else None

    def create_run(
        self, name: str, tags: Mapping[str, str], *, parent_id: str | None = None
    ) -> str:
        """A new run named ``name`` with ``tags`` (a child of ``parent_id``); its id."""
        all_tags = {k: str(v)[:TAG_LENGTH] for k, v in tags.items()}
        if parent_id is not None:
            all_tags[T.MLFLOW_PARENT] = parent_id
        return self.client.create_run(self.experiment_id, run_name=name, tags=all_tags).info.run_id

    def find_or_create(
        self,
        name: str,
        key_tags: Mapping[str, str],
        *,
        tags: Mapping[str, str] | None = None,
        parent_id: str | None = None,
        top_level: bool = False,
        lock: str | os.PathLike[str] | None = None,
    ) -> tuple[str, bool]:
        """The run identified by ``key_tags`` (under ``parent_id``), marked running again, or
        a new one with ``key_tags`` and ``tags``; returns ``(run_id, created)``.

        ``lock`` names a lock file that serialises processes sharing the store.
        """

        def find_or_create() -> tuple[str, bool]:
            found = self.find_run(key_tags, parent_id=parent_id, top_level=top_level)
            if found is not None:
                self.client.update_run(found.info.run_id, status="RUNNING")
                return found.info.run_id, False
            run_id = self.create_run(name, {**key_tags, **(tags or {})}, parent_id=parent_id)
            return run_id, True

        if lock is None:
            return find_or_create()
        with file_lock(lock):
            return find_or_create()

    def tags(self, run_id: str) -> dict[str, str]:
        return dict(self.client.get_run(run_id).data.tags)

    # ------------------------------------------------------------------ logging
    def log_params(self, run_id: str, params: Mapping[str, Any]) -> None:
        """Log the params the run does not have yet (a resumed run keeps its values).

        A param the run already holds with another value raises ValueError: params
        identify what a run computed.
        """
        from mlflow.entities import Param

        have = self.client.get_run(run_id).data.params
        values = {k: str(v)[:PARAM_LENGTH] for k, v in params.items()}
        changed = [k for k, v in values.items() if k in have and have[k] != v]
        if changed:
            raise ValueError(
                f"MLflow run {run_id} already has different values for {changed[:5]}; "
                "its params define what it computed, so this run belongs to other work"
            )
        new = [Param(k, v) for k, v in values.items() if k not in have]
        for i in range(0, len(new), PARAM_CHUNK):
            self.client.log_batch(run_id, params=new[i : i + PARAM_CHUNK])

    def log_metrics(self, run_id: str, metrics: Mapping[str, float], *, step: int = 0) -> None:
        """Log finite ``metrics`` at ``step`` (in chunks MLflow accepts)."""
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        items = [Metric(k, float(v), now, step) for k, v in metrics.items() if _finite_number(v)]
        self._log_metric_items(run_id, items)

    def log_curve(
        self, run_id: str, key: str, values: Sequence[float], steps: Sequence[int] | None = None
    ) -> None:
        """Log a curve: ``values[i]`` of ``key`` at step ``steps[i]`` (default ``i``)."""
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        steps = range(len(values)) if steps is None else steps
        items = [
            Metric(key, float(v), now, int(s))
            for v, s in zip(values, steps, strict=True)
            if _finite_number(v)
        ]
        self._log_metric_items(run_id, items)

    def _log_metric_items(self, run_id: str, items: list[Any]) -> None:
        for i in range(0, len(items), METRIC_CHUNK):
            self.client.log_batch(run_id, metrics=items[i : i + METRIC_CHUNK])

    def log_artifacts(
        self, run_id: str, files: Iterable[tuple[str | os.PathLike[str], str | None]]
    ) -> None:
        """Upload each existing ``(file, artifact folder)``; missing files are skipped."""
        for file, folder in files:
            if Path(file).is_file():
                self.client.log_artifact(run_id, str(file), folder)

    def log_dict(self, run_id: str, obj: Any, artifact_file: str) -> None:
        self.client.log_dict(run_id, obj, artifact_file)

    def set_tags(self, run_id: str, tags: Mapping[str, Any]) -> None:
        for key, value in tags.items():
            self.client.set_tag(run_id, key, str(value)[:TAG_LENGTH])

    def finish(self, run_id: str, status: str = "FINISHED") -> None:
        """End the run (``FINISHED``, ``FAILED`` or ``KILLED``)."""
        self.client.set_terminated(run_id, status)
