"""Keys of a plan's finished tasks, and the cache of their records.

A task's record depends on the task (start, goal, name) and on everything the pipeline
uses: the model's weights, the environment's triangles, the robot, the uncertainty, the
planner and the validation settings. :func:`plan_keys` hashes them into one key per task
and one key for the task set; a finished task's record is stored as
``<cache_dir>/<task name>-<key>.json``, so a re-run with the same inputs reads it back
instead of planning again, and any change of an input misses the cache.

Keys are the first 16 hex digits of a sha256 over canonical JSON (sorted keys).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tdcr_mdn.io import atomic_write_json, read_json
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.tasks import Task

CACHE_VERSION = 3  # bump when a task record changes meaning (3: P_robot collides edges exactly)
KEY_LENGTH = 16


def digest(obj: Any) -> str:
    """Hex sha256 of ``obj`` as canonical JSON (sorted keys; other objects as ``str``)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def network_sha256(network: Any) -> str:
    """Hex sha256 over a network's config and weights: the same model from any source
    (checkpoint file, registry, run) has the same hash.

    Args:
        network: a ``MixtureDensityNetwork`` (``config`` and ``state_dict()``).
    """
    h = hashlib.sha256(json.dumps(network.config, sort_keys=True, default=str).encode())
    for name, tensor in sorted(network.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def risk_model_sha256(risk: Any) -> str:
    """Hex sha256 over a risk model's actuation members (:func:`network_sha256` each) and
    its training support."""
    h = hashlib.sha256()
    for member in risk.actuation.members:
        h.update(network_sha256(member).encode())
    support = getattr(risk.actuation, "support", None)
    if support is not None:
        h.update(np.ascontiguousarray(support, dtype=np.float64).tobytes())
    return h.hexdigest()


def environment_sha256(env: Environment) -> str:
    """Hex sha256 over an environment's free-space rule, vertices and faces."""
    h = hashlib.sha256(env.free_space.encode())
    h.update(np.ascontiguousarray(env.vertices).tobytes())
    h.update(np.ascontiguousarray(env.faces).tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class PlanKeys:
    """The keys of a task set.

    Attributes:
        model_sha256: :func:`network_sha256` of the model.
        common: hash of every input shared by the tasks (model, environment, robot, ...).
        tasks: one key per task, in the set's order.
        plan: hash of the whole set (finds the plan's MLflow parent run).
    """

    model_sha256: str
    common: str
    tasks: tuple[str, ...]
    plan: str


def common_key(
    *,
    model_sha256: str,
    env_sha256: str,
    risk_sha256: str | None = None,
    robot: Mapping[str, Any],
    uncertainty: Mapping[str, Any],
    planner: Mapping[str, Any],
    validation: Mapping[str, Any],
) -> str:
    """Key of the inputs every task of a plan shares.

    Args:
        model_sha256: :func:`network_sha256` of the model.
        env_sha256: :func:`environment_sha256` of the environment.
        risk_sha256: :func:`risk_model_sha256` of the risk model.
        robot, uncertainty, planner, validation: the plain (resolved) config blocks.
    """
    common = {
        "version": CACHE_VERSION,
        "model": model_sha256,
        "env": env_sha256,
        "risk": risk_sha256,
        "robot": robot,
        "uncertainty": uncertainty,
        "planner": planner,
        "validation": validation,
    }
    return digest(common)[:KEY_LENGTH]


def task_key(common: str, task: Task) -> str:
    """Key of one task under the shared inputs ``common`` (:func:`common_key`)."""
    return digest({"common": common, "task": task.to_dict()})[:KEY_LENGTH]


def plan_keys(
    tasks: Sequence[Task],
    *,
    network: Any,
    env: Environment,
    risk: Any = None,
    robot: Mapping[str, Any],
    uncertainty: Mapping[str, Any],
    planner: Mapping[str, Any],
    validation: Mapping[str, Any],
) -> PlanKeys:
    """The keys of ``tasks`` planned with ``network`` in ``env``.

    Args:
        tasks: the task set.
        network: the model (``MixtureDensityNetwork``).
        env: the environment.
        risk: the risk model (``RiskModel``), or None.
        robot, uncertainty, planner, validation: the plain (resolved) config blocks.
    """
    model = network_sha256(network)
    common = common_key(
        model_sha256=model,
        env_sha256=environment_sha256(env),
        risk_sha256=None if risk is None else risk_model_sha256(risk),
        robot=robot,
        uncertainty=uncertainty,
        planner=planner,
        validation=validation,
    )
    keys = tuple(task_key(common, task) for task in tasks)
    plan = digest({"common": common, "tasks": list(keys)})[:KEY_LENGTH]
    return PlanKeys(model, common, keys, plan)


def task_record_file(cache_dir: str | os.PathLike[str], task: Task, key: str) -> Path:
    """Where the record of ``task`` with ``key`` is cached: ``<cache_dir>/<name>-<key>.json``."""
    return Path(cache_dir) / f"{task.name}-{key}.json"


def read_task_record(
    cache_dir: str | os.PathLike[str], task: Task, key: str
) -> dict[str, Any] | None:
    """The cached record of ``task`` with ``key``, or None when it has not finished."""
    return read_json(task_record_file(cache_dir, task, key))


def write_task_record(
    cache_dir: str | os.PathLike[str], task: Task, key: str, record: Mapping[str, Any]
) -> Path:
    """Cache a finished task's record (atomically); returns the file."""
    file = task_record_file(cache_dir, task, key)
    atomic_write_json(file, record)
    return file
