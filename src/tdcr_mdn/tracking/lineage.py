"""What a run used: its data sets as MLflow run inputs and the model it ran, by name.

* :func:`split_input`: a data split as an MLflow ``DatasetInput`` (name ``<data>/<split>``,
  digest :func:`split_digest`, the sha256 over the split's array hashes that a training job
  keys its data by, context ``training``, ``test`` or ``evaluation``), shown in the run's
  "Datasets used" and the runs table's dataset column.
* :func:`model_links`: the tags that name the model an evaluation, plan or risk run used:
  its registered version and aliases (``tdcr.model_version``, ``tdcr.model_aliases``), its
  training run and sweep (``tdcr.model_run_id``, ``tdcr.sweep``,
  ``tdcr.sweep_parent_run_id``) and the hash of the data it was trained on
  (``tdcr.model_data_sha256``), so two runs of the same stage can be told apart.
* :func:`model_inputs`: the data sets the model was trained on (its training run's
  inputs), logged as inputs of the runs that use the model.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mlflow.entities import Dataset, DatasetInput, InputTag

from tdcr_mdn.io import sha256_json
from tdcr_mdn.tracking import tags as T

log = logging.getLogger(__name__)

DATASET_CONTEXT = "mlflow.data.context"  # MLflow's input tag: what the run did with it
DATA_PARAM = "data.sha256"  # the training job's param: sha256 of its splits' array hashes
SWEEP_PARAM = "sweep_name"  # the sweep parent's param


def array_hashes(meta: Mapping[str, Any]) -> dict[str, Any]:
    """``{array: sha256}`` of a split's ``meta.json`` (sorted by name)."""
    arrays = meta.get("arrays", {})
    return {k: v.get("sha256") for k, v in sorted(arrays.items())}


def split_digest(meta: Mapping[str, Any]) -> str:
    """The split's digest: 16 hex digits of the sha256 over its array hashes."""
    return sha256_json(array_hashes(meta))[:16]


def split_input(path: str | Path, meta: Mapping[str, Any], context: str) -> DatasetInput:
    """The split in folder ``path`` (with its ``meta.json`` ``meta``) as a run input named
    ``<data set>/<split>`` (e.g. ``default/train``) used for ``context``."""
    path = Path(path)
    dataset = Dataset(
        name=f"{path.parent.name}/{path.name}",
        digest=split_digest(meta),
        source_type="local",
        source=json.dumps({"uri": str(path)}),
        profile=json.dumps(meta.get("counts", {}), sort_keys=True, default=str),
    )
    return DatasetInput(dataset, tags=[InputTag(DATASET_CONTEXT, context)])


def model_inputs(client: Any, model_run_id: str | None) -> list[DatasetInput]:
    """The data-set inputs of the model's training run, with context ``model-<context>``
    (``model-training``, ...); none when the run is unknown or not in this store."""
    if not model_run_id:
        return []
    try:
        inputs = client.get_run(model_run_id).inputs.dataset_inputs
    except Exception as err:  # a run of another store: the tags keep the link we have
        log.warning("model run %s not in the tracking store (%s)", model_run_id, err)
        return []
    out = []
    for item in inputs:
        tags = {t.key: t.value for t in item.tags}
        context = f"model-{tags.get(DATASET_CONTEXT, 'training')}"
        out.append(DatasetInput(item.dataset, tags=[InputTag(DATASET_CONTEXT, context)]))
    return out


def model_links(client: Any, uri: str, run_id: str | None, parent_run_id: str | None) -> dict:
    """Tags naming the model of ``uri`` (its training run ``run_id``, its sweep's parent
    ``parent_run_id``): see the module docstring. Links that the store cannot tell (a file
    model never registered, a run of another store) are left out."""
    links: dict[str, str] = {T.MODEL_URI: uri}
    if run_id:
        links[T.MODEL_RUN] = run_id
    if parent_run_id:
        links[T.SWEEP_PARENT] = parent_run_id
    if client is None:
        return links
    version = _registered_version(client, uri, run_id)
    if version is not None:  # read in full: a search leaves the aliases out
        version = client.get_model_version(version.name, str(version.version))
        links[T.MODEL_VERSION] = f"{version.name}/{version.version}"
        links[T.MODEL_ALIASES] = ",".join(sorted(getattr(version, "aliases", []) or []))
        run_id = run_id or version.run_id
        links.setdefault(T.MODEL_RUN, version.run_id or "")
    run = _run(client, run_id)
    if run is not None:
        links[T.MODEL_DATA_SHA] = run.data.params.get(DATA_PARAM, "")
        links.setdefault(T.SWEEP_PARENT, run.data.tags.get(T.MLFLOW_PARENT, ""))
    parent = _run(client, links.get(T.SWEEP_PARENT))
    if parent is not None:
        name = parent.data.params.get(SWEEP_PARAM) or parent.data.tags.get(T.MLFLOW_RUN_NAME)
        links[T.SWEEP] = name or ""
    return {k: v for k, v in links.items() if v}


def _run(client: Any, run_id: str | None) -> Any | None:
    """The run ``run_id`` of the store, or None (no id, or a run of another store)."""
    if not run_id:
        return None
    try:
        return client.get_run(run_id)
    except Exception as err:  # MLflow raises several types for a missing run
        log.warning("run %s not in the tracking store (%s)", run_id, err)
        return None


def _registered_version(client: Any, uri: str, run_id: str | None) -> Any | None:
    """The registry version ``uri`` names (``models:/<name>/<version>``, ``@<alias>``,
    ``/latest``), else the newest version registered from ``run_id``; None if there is none."""
    try:
        if uri.startswith("models:/"):
            ref = uri.removeprefix("models:/")
            if "@" in ref:
                return client.get_model_version_by_alias(*ref.split("@", 1))
            name, _, version = ref.partition("/")
            if version.isdigit():
                return client.get_model_version(name, version)
            versions = client.search_model_versions(f"name = '{name}'")
            return max(versions, key=lambda v: int(v.version)) if versions else None
        if run_id:
            versions = client.search_model_versions(f"run_id = '{run_id}'")
            return max(versions, key=lambda v: int(v.version)) if versions else None
    except Exception as err:  # no registry (or no such model) in this store
        log.warning("no registered version for %s (%s)", uri, err)
    return None


def model_lineage(client: Any, ref: Any) -> tuple[dict[str, str], list[DatasetInput]]:
    """``(tags, inputs)`` of a run that uses the model of ``ref`` (a
    ``tdcr_mdn.tracking.artifacts.ModelRef``: ``uri``, ``run_id``, ``parent_run_id``):
    :func:`model_links` and :func:`model_inputs`."""
    links = model_links(client, ref.uri, ref.run_id, ref.parent_run_id)
    return links, model_inputs(client, links.get(T.MODEL_RUN))


def link_model(tracker: Any, run_id: str, ref: Any, *inputs: DatasetInput) -> None:
    """Tag the run ``run_id`` of ``tracker`` with the links of the model of ``ref``
    (:func:`model_lineage`) and log ``inputs`` and the model's training data as its inputs."""
    links, model_data = model_lineage(tracker.client, ref)
    tracker.set_tags(run_id, links)
    tracker.log_inputs(run_id, [*inputs, *model_data])
