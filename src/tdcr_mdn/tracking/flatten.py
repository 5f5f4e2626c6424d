"""Nested configs and records as flat MLflow params and metrics: the one flattener.

No MLflow import here: stage libraries (e.g. the evaluation's timing metrics) name their
metrics with these functions without loading the tracker.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any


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


def finite_number(value: Any) -> bool:
    """True for ints, floats and booleans that are finite."""
    return isinstance(value, int | float) and math.isfinite(float(value))


def metrics_of(tree: Any, prefix: str) -> dict[str, float]:
    """MLflow metrics of a nested summary: ``{prefix/a/b: value}`` for its finite numbers
    (booleans as 0/1); strings, lists and None are left out."""
    return {
        f"{prefix}/{key}": float(value)
        for key, value in flatten(tree, sep="/").items()
        if finite_number(value)
    }


# characters MLflow refuses in metric names (it allows letters, digits, _ - . space : /)
_NOT_IN_METRIC_NAMES = re.compile(r"[^\w\-. :/]")


def metric_name_part(text: str) -> str:
    """``text`` usable inside an MLflow metric name: other characters become ``_``."""
    return _NOT_IN_METRIC_NAMES.sub("_", text)


# numeric fields that identify a record rather than measure it, and their name tags
_ID_NUMBERS = (("batch", "b"), ("threads", "t"))


def record_metrics(records: Sequence[Mapping[str, Any]], prefix: str) -> dict[str, float]:
    """Benchmark-style records as
    ``{prefix/<string fields>/b<batch>/t<threads>/<numeric field>}``.

    A record's string values (and its ``batch`` and ``threads``, where it has them)
    identify it, with characters MLflow refuses replaced (``metric_name_part``); its
    other finite numbers are the metrics (booleans left out).
    """
    out: dict[str, float] = {}
    for record in records:
        ids = [metric_name_part(v) for v in record.values() if isinstance(v, str)]
        ids += [f"{tag}{record[key]}" for key, tag in _ID_NUMBERS if key in record]
        head = "/".join([prefix, *ids])
        for key, value in record.items():
            numeric = not isinstance(value, bool) and finite_number(value)
            if key not in ("batch", "threads") and numeric:
                out[f"{head}/{key}"] = float(value)
    return out
