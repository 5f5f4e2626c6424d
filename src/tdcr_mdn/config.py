"""Structured configs: typed schemas of the config groups and the one way to build them.

Every config group that library code reads has a dataclass schema: the robot, sensor,
uncertainty and data presets (next to the code that uses them), the evaluation metrics,
the planner's validation, and the blocks shared by several stages defined here (paths,
tracking, checkpoint). ``tdcr_mdn.cli`` registers them in Hydra's ConfigStore as
``<group>/schema`` (``schema/<name>`` for blocks of a primary config); each YAML file
extends its schema in its defaults list, so Hydra checks names and types when it composes:

    # conf/uncertainty/hysteresis.yaml
    defaults:
      - schema
      - _self_

Library code turns a composed (or hand-written) mapping into the typed object with
:func:`build`, which checks the same and says which key is wrong and what is allowed.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import (
    ConfigAttributeError,
    ConfigKeyError,
    MissingMandatoryValue,
    OmegaConfBaseException,
)

S = TypeVar("S")


def _allowed(schema: type) -> list[str]:
    return sorted(f.name for f in dataclasses.fields(schema) if f.init and f.name[0] != "_")


def build(schema: type[S], values: Any, *, field: str) -> S:
    """An instance of the dataclass ``schema`` from ``values`` (a mapping or DictConfig).

    Keys missing from ``values`` take the schema's defaults. An unknown key, a value of the
    wrong type or a missing mandatory value raises ValueError naming ``field.<key>``, the
    value and what is allowed; the dataclass's own ``__post_init__`` checks then run.
    An instance of ``schema`` is returned as it is.
    """
    if isinstance(values, schema):
        return values
    if not isinstance(values, Mapping | DictConfig):
        raise TypeError(f"{field}={values!r}: expected a mapping of {schema.__name__} fields")
    if isinstance(values, DictConfig):
        values = OmegaConf.to_container(values, resolve=True)
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), values)
        return OmegaConf.to_object(merged)  # type: ignore[return-value]
    except (ConfigKeyError, ConfigAttributeError) as err:
        key = _locate(values, str(err.full_key or getattr(err, "key", "?")))
        owner = err.object_type if dataclasses.is_dataclass(err.object_type) else schema
        parent, _, leaf = key.rpartition(".")
        raise ValueError(
            f"{field}{'.' + parent if parent else ''}: unknown keys {[leaf]}; "
            f"allowed: {_allowed(owner)}"
        ) from None
    except MissingMandatoryValue as err:
        raise ValueError(f"{field}.{_locate(values, err.full_key)}: missing value") from None
    except OmegaConfBaseException as err:  # wrong types and anything else OmegaConf refuses
        message = str(err.msg).splitlines()[0]
        raise ValueError(f"{field}.{_locate(values, err.full_key)}: {message}") from None


def _paths(tree: Any, prefix: str = "") -> list[str]:
    """Every dotted path in nested mappings/lists (``cameras.1.pos.0``)."""
    if isinstance(tree, Mapping):
        items: Any = tree.items()
    elif isinstance(tree, list | tuple):
        items = enumerate(tree)
    else:
        return [prefix]
    out = [prefix] if prefix else []
    for key, value in items:
        out += _paths(value, f"{prefix}.{key}" if prefix else str(key))
    return out


def _locate(values: Any, key: Any) -> str:
    """OmegaConf names a bad key relative to the list element that holds it; find the
    full path of that key in ``values`` (``cameras[1].pos[0]``) where it is unambiguous."""
    text = str(key).replace("[", ".").replace("]", "")
    matches = [p for p in _paths(values) if p == text or p.endswith("." + text)]
    found = matches[0] if len(matches) == 1 else text
    parts = found.split(".")
    return "".join(f"[{p}]" if p.isdigit() else f".{p}" for p in parts).lstrip(".")


NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+=-]{0,127}")
"""What a name that becomes part of a file or folder name may be: a letter or digit, then
up to 127 letters, digits and ``. _ + = -`` (no separators, no ``..``, nothing hidden)."""


def path_name(field: str, value: Any) -> str:
    """``value`` as a name that is safe to join onto an output folder, or ValueError.

    Task names, data set names, sweep and job names, environment and objective names
    become parts of paths; a name like ``../x`` or ``/tmp/x`` would write outside the
    output folders, so every such name from a config or a file passes through here.
    """
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value) or ".." in value:
        raise ValueError(
            f"{field}={value!r}: not allowed as a name, which becomes part of a file or "
            "folder name; allowed: a letter or digit, then up to 127 letters, digits "
            "and . _ + = - (no path separators, no '..')"
        )
    return value


def to_plain(values: Any) -> Any:
    """A DictConfig/ListConfig (resolved) or dataclass as plain dicts and lists."""
    if OmegaConf.is_config(values):
        return OmegaConf.to_container(values, resolve=True)
    if dataclasses.is_dataclass(values) and not isinstance(values, type):
        return dataclasses.asdict(values)
    return values


# ---------------------------------------------------------------------- shared schemas
@dataclass
class PathsConfig:
    """Fixed output locations (``conf/paths/``); relative to the working directory."""

    root_dir: str = "."
    data_dir: str = MISSING
    models_dir: str = MISSING
    reports_dir: str = MISSING
    cache_dir: str = MISSING
    sweeps_dir: str = MISSING  # every multirun's summary: <sweeps_dir>/<sweep_name>.json


@dataclass
class TrackingConfig:
    """The MLflow store (``conf/tracking/``); ``MLFLOW_TRACKING_URI`` overrides ``uri``."""

    uri: str = MISSING
    # the kind of work (simulate, sweeps, evaluate, plan, bench, risk): each primary config
    # sets it; the experiment is ``<project>/<kind>`` (``conf/tracking/default.yaml``)
    kind: str = MISSING
    # ``tdcr-mdn-adhoc`` by default; the pipeline's commands (dvc.yaml) pass
    # ``tracking.project=tdcr-mdn``, so ad-hoc and test runs never land in its experiments
    project: str = "tdcr-mdn-adhoc"
    experiment: str = "${tracking.project}/${tracking.kind}"
    description: str | None = None  # the experiment's description (None: the kind's own)
    artifact_location: str | None = None
    enabled: bool = True


@dataclass
class CheckpointConfig:
    """Which trained MDN a stage uses (``checkpoint:`` of evaluate, plan, bench mdn).

    Attributes:
        uri: a checkpoint file (``.pt``/``.ckpt``) or an MLflow URI (``models:/...``,
            ``runs:/...``); null: a model of the sweep ``sweep``.
        k: with ``uri`` null, the sweep's job with this many components (null: the
            selected one).
        registry: registered model whose latest version is used when there is no sweep
            summary (null: no such fallback).
        sweep: the multirun whose summary ``<paths.sweeps_dir>/<sweep>.json`` names the
            models (the pipeline's K sweep ``n_components`` by default).
    """

    uri: str | None = None
    k: int | None = None
    registry: str | None = None
    sweep: str = "n_components"

    def __post_init__(self) -> None:
        path_name("checkpoint.sweep", self.sweep)
        if self.k is not None and self.k < 1:
            raise ValueError(f"checkpoint.k={self.k}: must be an integer >= 1 (or null)")
        if self.k is not None and self.uri is not None:
            raise ValueError(
                f"checkpoint.k={self.k} and checkpoint.uri={self.uri!r}: give one of them "
                "(checkpoint.k picks a model of the sweep)"
            )
