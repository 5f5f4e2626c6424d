"""MLflow runs: one client set-up, find-or-create by tags, chunked logging, one flatten.

The flatteners that turn nested configs and records into params and metrics are in
:mod:`tdcr_mdn.tracking.flatten` (re-exported here).

The embedded default store is an SQLite file in the project with an explicit artifact
folder (MLflow 3 refuses the old ``./mlruns`` file store); ``MLFLOW_TRACKING_URI`` in the
environment points every stage at a server instead. Every stage talks to MLflow through a
:class:`Tracker` (``Tracker.from_config(cfg.tracking)``); library code below this layer
never touches the tracker.

:func:`open_store` is the first touch of a store: an SQLite store is created and migrated
under a lock file beside the ``.db`` (``<db>.lock``), so jobs started together on a fresh
store do not race in MLflow's migration; a server is asked once, with a short timeout,
whether it answers, so an unreachable one fails in seconds with the way to the local store.

Every experiment is marked as machine-learning work (tag ``mlflow.experimentKind`` =
``custom_model_development``, so MLflow 3 opens it in its runs view, not the GenAI one) and
carries a description (``mlflow.note.content``). Every run gets MLflow's context tags
(``mlflow.source.name``/``type``, ``mlflow.user``, and the git commit of the tdcr-mdn source
that ran), and a stage's run starts when the stage started (``Tracker.opened_ms``, the
moment the command line connected), not when it logs.

Opening an SQLite store that was copied or moved re-points its artifact locations to the
new folder (:mod:`tdcr_mdn.tracking.locations`).
"""

from __future__ import annotations

import contextlib
import os
import time
import urllib.error
import urllib.request
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import mlflow
from mlflow.entities import Metric, Param
from mlflow.exceptions import MlflowException
from mlflow.tracking import MlflowClient
from mlflow.tracking.context.registry import resolve_tags
from mlflow.utils import git_utils
from omegaconf import OmegaConf

from tdcr_mdn.io import file_lock
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.experiments import experiment_description
from tdcr_mdn.tracking.flatten import finite_number, flatten, metrics_of, params_of, record_metrics
from tdcr_mdn.tracking.locations import follow_store, mark_experiment, sqlite_file

__all__ = [
    "Tracker",
    "check_reachable",
    "config_dict",
    "context_tags",
    "flatten",
    "last_steps",
    "metrics_of",
    "now_ms",
    "open_store",
    "params_of",
    "record_metrics",
    "resolve_tracking_uri",
    "setup_mlflow",
    "store_lock",
]

PARAM_CHUNK = 100  # MLflow's limit of params per log_batch
METRIC_CHUNK = 500
PARAM_LENGTH = 6000  # MLflow's limit of a param value
TAG_LENGTH = 5000
REACH_TIMEOUT_S = 5.0  # how long the first request to a tracking server may take
LOCAL_STORE_HINT = "tracking.uri=sqlite:///mlflow.db"
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"  # MLflow 3's view of an experiment
ML_EXPERIMENT_KIND = "custom_model_development"  # its machine-learning (runs) view
NOTE_TAG = "mlflow.note.content"  # an experiment's or run's description
GIT_TAGS = {
    "mlflow.source.git.commit": git_utils.get_git_commit,
    "mlflow.source.git.branch": git_utils.get_git_branch,
    "mlflow.source.git.repoURL": git_utils.get_git_repo_url,
}
PACKAGE_DIR = Path(__file__).resolve().parents[1]  # src/tdcr_mdn: the code that runs


def now_ms() -> int:
    """The time now in milliseconds since the epoch (MLflow's run times)."""
    return int(time.time() * 1000)


_CONTEXT: dict[str, str] = {}


def context_tags() -> dict[str, str]:
    """MLflow's standard context tags of this process (``mlflow.source.name``,
    ``mlflow.source.type``, ``mlflow.user``, ...) with the git commit, branch and remote of
    the tdcr-mdn source that runs (not of the console script's folder); computed once."""
    if not _CONTEXT:
        tags = {k: str(v) for k, v in resolve_tags().items() if k != "mlflow.runName"}
        for key, lookup in GIT_TAGS.items():
            value = lookup(str(PACKAGE_DIR))
            if value:
                tags[key] = value
        _CONTEXT.update(tags)
    return dict(_CONTEXT)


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


def store_lock(uri: str) -> Path | None:
    """The lock file beside an SQLite store's ``.db`` (``<db>.lock``); None for a server."""
    if not uri.startswith("sqlite:///"):
        return None
    db = Path(uri.removeprefix("sqlite:///").split("?", 1)[0])
    return db.with_name(db.name + ".lock")


def check_reachable(uri: str, *, timeout: float = REACH_TIMEOUT_S) -> None:
    """Fail within ``timeout`` seconds when the ``http(s)://`` tracking server ``uri`` does
    not answer (any HTTP answer counts); other URIs pass.

    Raises:
        ConnectionError: naming the URI, the cause and how to use the local store instead.
    """
    if not uri.startswith(("http://", "https://")):
        return
    try:
        with urllib.request.urlopen(uri.rstrip("/") + "/health", timeout=timeout):
            return
    except urllib.error.HTTPError:
        return  # it answered: up, perhaps asking for credentials
    except (urllib.error.URLError, OSError, ValueError) as err:
        cause = getattr(err, "reason", err)
    if os.environ.get("MLFLOW_TRACKING_URI") == uri:
        where = "MLFLOW_TRACKING_URI"
        local = "unset MLFLOW_TRACKING_URI (the config's tracking.uri, a local SQLite store by "
        local += "default, is then used)"
    else:
        where, local = "tracking.uri", f"pass {LOCAL_STORE_HINT}"
    raise ConnectionError(
        f"the MLflow tracking server {uri} ({where}) does not answer within {timeout:g} s "
        f"({cause}): start it or fix the address; to use the local store instead, {local}; "
        "or run without tracking: tracking.enabled=false"
    ) from None


def open_store(tracking_uri: str | None) -> str:
    """Resolve the store's URI (:func:`resolve_tracking_uri`), check that a server answers,
    point MLflow at it and make sure it exists; return the URI.

    An SQLite store is created and migrated under :func:`store_lock`, so that processes
    starting together on a fresh store never run MLflow's migration at the same time.
    """
    uri = resolve_tracking_uri(tracking_uri)
    check_reachable(uri)
    mlflow.set_tracking_uri(uri)
    lock = store_lock(uri)
    if lock is not None:
        with file_lock(lock):
            mlflow.search_experiments(max_results=1)  # creates and migrates a fresh store
            follow_store(MlflowClient(uri), sqlite_file(uri))  # a copied store's artifacts
    return uri


def setup_mlflow(
    tracking_uri: str | None,
    experiment: str,
    artifact_location: str | None,
    description: str | None = None,
) -> str:
    """Point MLflow at the store (:func:`open_store`) and make sure ``experiment`` exists,
    marked as machine-learning work and described (:func:`describe_experiment`); return
    its id.

    ``artifact_location`` is used only when the experiment is created (a local
    folder is made absolute), which keeps artifacts out of the working directory.
    """
    uri = open_store(tracking_uri)
    os.environ["MLFLOW_TRACKING_URI"] = uri  # Lightning's MLFlowLogger reads it
    lock = store_lock(uri)
    with file_lock(lock) if lock is not None else contextlib.nullcontext():
        exp_id = _find_or_create_experiment(experiment, artifact_location)
        describe_experiment(MlflowClient(uri), exp_id, description)  # one writer at a time
        if lock is not None:  # its artifact locations follow the store when it is copied
            mark_experiment(MlflowClient(uri), exp_id, sqlite_file(uri))
    mlflow.set_experiment(experiment_id=exp_id)
    return exp_id


def describe_experiment(client: Any, experiment_id: str, description: str | None) -> None:
    """Tag the experiment ``mlflow.experimentKind=custom_model_development`` (MLflow 3 then
    opens its runs, not the GenAI view) and ``mlflow.note.content=description``, each only
    where it has none (a kind or description set in the UI is kept)."""
    have = client.get_experiment(experiment_id).tags
    wanted = {EXPERIMENT_KIND_TAG: ML_EXPERIMENT_KIND, NOTE_TAG: description}
    for key, value in wanted.items():
        if value and not have.get(key):
            client.set_experiment_tag(experiment_id, key, value)


def _find_or_create_experiment(experiment: str, artifact_location: str | None) -> str:
    exp = mlflow.get_experiment_by_name(experiment)
    if exp is not None:
        return exp.experiment_id
    location = None
    if artifact_location:
        if "://" in artifact_location:
            location = artifact_location
        else:
            folder = Path(artifact_location).resolve()
            folder.mkdir(parents=True, exist_ok=True)
            location = folder.as_uri()
    try:
        return mlflow.create_experiment(experiment, artifact_location=location)
    except MlflowException:  # another job on the same server created it just now
        exp = mlflow.get_experiment_by_name(experiment)
        if exp is None:
            raise
        return exp.experiment_id


def last_steps(client: MlflowClient, run_id: str) -> dict[str, int]:
    """The last step of every metric the run ``run_id`` holds (a resumed job logs only
    later steps: MLflow cannot replace a value)."""
    return {
        key: max(m.step for m in client.get_metric_history(run_id, key))
        for key in client.get_run(run_id).data.metrics
    }


def config_dict(cfg: Any) -> dict[str, Any]:
    """A composed config as a plain dict (resolved, without ``hydra``) for ``config.yaml``."""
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
        uri: the store's URI.
    """

    def __init__(self, client: Any, experiment_id: str, uri: str | None = None) -> None:
        self.client = client
        self.experiment_id = experiment_id
        self.uri = uri  # the store's resolved URI (what Lightning's MLFlowLogger needs)
        # when the tracker was made: a command line connects first, so this is the start of
        # its stage, the start time of the stage's run (``create_run(start_time=...)``)
        self.opened_ms = now_ms()

    @classmethod
    def connect(
        cls,
        uri: str | None,
        experiment: str,
        artifact_location: str | None = None,
        description: str | None = None,
    ) -> Tracker:
        """Set MLflow up for ``uri`` (``MLFLOW_TRACKING_URI`` wins) and ``experiment``."""
        experiment_id = setup_mlflow(uri, experiment, artifact_location, description)
        resolved = mlflow.get_tracking_uri()  # what setup_mlflow resolved and opened
        return cls(MlflowClient(resolved), experiment_id, resolved)

    @classmethod
    def from_config(cls, tracking: Mapping[str, Any]) -> Tracker | None:
        """The tracker of a ``tracking:`` block (``conf/tracking/``); None when disabled.

        The experiment's description is ``tracking.description`` or that of its kind
        (:data:`tdcr_mdn.tracking.experiments.EXPERIMENT_DESCRIPTIONS`)."""
        if not tracking.get("enabled", True):
            return None
        description = tracking.get("description") or experiment_description(
            tracking.get("kind"), tracking.get("project")
        )
        return cls.connect(
            tracking.get("uri"),
            str(tracking["experiment"]),
            tracking.get("artifact_location"),
            description,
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
        self,
        name: str,
        tags: Mapping[str, str],
        *,
        parent_id: str | None = None,
        start_time: int | None = None,
    ) -> str:
        """A new run named ``name`` with ``tags`` and MLflow's context tags
        (:func:`context_tags`), a child of ``parent_id``, started at ``start_time`` (ms since
        the epoch; None: now; a stage passes ``self.opened_ms``); its id."""
        all_tags = {k: str(v)[:TAG_LENGTH] for k, v in {**context_tags(), **tags}.items()}
        if parent_id is not None:
            all_tags[T.MLFLOW_PARENT] = parent_id
        run = self.client.create_run(
            self.experiment_id, start_time=start_time, run_name=name, tags=all_tags
        )
        return run.info.run_id

    def find_or_create(
        self,
        name: str,
        key_tags: Mapping[str, str],
        *,
        tags: Mapping[str, str] | None = None,
        parent_id: str | None = None,
        top_level: bool = False,
        lock: str | os.PathLike[str] | None = None,
        start_time: int | None = None,
    ) -> tuple[str, bool]:
        """The run identified by ``key_tags`` (under ``parent_id``), marked running again, or
        a new one with ``key_tags`` and ``tags`` (started at ``start_time``, see
        :meth:`create_run`); returns ``(run_id, created)``.

        ``lock`` names a lock file that serialises processes sharing the store.
        """

        def find_or_create() -> tuple[str, bool]:
            found = self.find_run(key_tags, parent_id=parent_id, top_level=top_level)
            if found is not None:
                self.client.update_run(found.info.run_id, status="RUNNING")
                return found.info.run_id, False
            all_tags = {**key_tags, **(tags or {})}
            run_id = self.create_run(name, all_tags, parent_id=parent_id, start_time=start_time)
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
        now = int(time.time() * 1000)
        items = [Metric(k, float(v), now, step) for k, v in metrics.items() if finite_number(v)]
        self._log_metric_items(run_id, items)

    def log_curve(
        self, run_id: str, key: str, values: Sequence[float], steps: Sequence[int] | None = None
    ) -> None:
        """Log a curve: ``values[i]`` of ``key`` at step ``steps[i]`` (default ``i``)."""
        now = int(time.time() * 1000)
        steps = range(len(values)) if steps is None else steps
        items = [
            Metric(key, float(v), now, int(s))
            for v, s in zip(values, steps, strict=True)
            if finite_number(v)
        ]
        self._log_metric_items(run_id, items)

    def log_points(self, run_id: str, points: Iterable[tuple[str, float, int]]) -> None:
        """Log ``(key, value, step)`` points of several curves at once (non-finite dropped)."""
        now = int(time.time() * 1000)
        items = [Metric(k, float(v), now, int(s)) for k, v, s in points if finite_number(v)]
        self._log_metric_items(run_id, items)

    def metric_history(self, run_id: str) -> dict[str, list[tuple[int, float, int]]]:
        """Every metric of the run as ``{key: [(step, value, timestamp ms), ...]}`` by step
        (what :meth:`log_history` replays into another run)."""
        out = {}
        for key in sorted(self.client.get_run(run_id).data.metrics):
            points = self.client.get_metric_history(run_id, key)
            out[key] = sorted((int(m.step), float(m.value), int(m.timestamp)) for m in points)
        return out

    def log_history(self, run_id: str, history: Mapping[str, Iterable[Sequence[float]]]) -> int:
        """Replay a :meth:`metric_history` (``(step, value, timestamp ms)`` points, the
        original timestamps kept) into ``run_id``; a curve's steps the run already holds are
        not logged again. Returns the number of points logged."""
        last = last_steps(self.client, run_id)
        items = [
            Metric(key, float(value), int(stamp), int(step))
            for key, points in history.items()
            for step, value, stamp in points
            if int(step) > last.get(key, -1) and finite_number(value)
        ]
        self._log_metric_items(run_id, items)
        return len(items)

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

    def finish(self, run_id: str, status: str = "FINISHED", end_time: int | None = None) -> None:
        """End the run (``FINISHED``, ``FAILED`` or ``KILLED``) at ``end_time`` (ms; None: now)."""
        self.client.set_terminated(run_id, status, end_time=end_time)

    def log_inputs(self, run_id: str, datasets: Sequence[Any]) -> None:
        """Log ``mlflow.entities.DatasetInput`` s as the run's inputs, but those it already
        has (same name and digest: MLflow keeps one input per data set and run)."""

        def ident(item: Any) -> tuple[str, str]:
            return item.dataset.name, item.dataset.digest

        have = {ident(i) for i in self.client.get_run(run_id).inputs.dataset_inputs}
        new = [d for d in datasets if ident(d) not in have]
        if new:
            self.client.log_inputs(run_id, datasets=new)

    @contextlib.contextmanager
    def finishing(self, run_id: str) -> Iterator[str]:
        """End ``run_id`` when the block ends: ``FINISHED``, or ``FAILED`` when it raises."""
        try:
            yield run_id
        except BaseException:
            self.finish(run_id, "FAILED")
            raise
        self.finish(run_id)
