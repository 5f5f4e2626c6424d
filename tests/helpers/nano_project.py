"""A whole nano project for the evaluation and notebook tests: data, a K sweep, an evaluation.

Built once per test session (``build_nano_project`` caches it under pytest's base temp
folder) with the entry points' own ``run(cfg)`` functions and a temporary SQLite MLflow
store: ``tdcr-simulate data=nano`` (``data/nano/{train,test}``, 6 + 2 configurations),
a ``tdcr-train`` sweep over K = 1, 2 (two epochs; parent run, children, registry) and
``tdcr-evaluate`` of the selected model with both physics baselines (``reports/eval.json``).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from tests.helpers.configs import TINY_TRAINING, compose_config

TRAIN_FAST = [
    *TINY_TRAINING,
    "trainer.max_epochs=2",
    "sweep=n_components",
    "sweep_name=n_components",
    "registry.name=tdcr-mdn-nano",
]
# evaluation knobs that keep a nano evaluation to seconds
EVAL_FAST = [
    "data=nano",
    "metrics.hdr_samples=1024",
    "metrics.oracle_points=200",
    "metrics.tube_fit_configurations=6",
    "metrics.shape_samples=500",
    "++metrics.figure_samples=300",
    "++metrics.latency_repeats=3",
]


@dataclass(frozen=True)
class NanoProject:
    root: Path
    tracking_uri: str
    sweep: dict[str, Any]
    evaluation: dict[str, Any]

    def compose(self, config_name: str, *overrides: str) -> DictConfig:
        fast = EVAL_FAST if config_name == "evaluate" else TRAIN_FAST
        return compose_config(
            config_name,
            f"paths.root_dir={self.root}",
            f"tracking.uri={self.tracking_uri}",
            *fast,
            *overrides,
        )


@contextlib.contextmanager
def tracking_env(uri: str) -> Iterator[None]:
    """``MLFLOW_TRACKING_URI=uri`` inside, the previous value (or none) restored after."""
    previous = os.environ.get("MLFLOW_TRACKING_URI")
    os.environ["MLFLOW_TRACKING_URI"] = uri
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("MLFLOW_TRACKING_URI", None)
        else:
            os.environ["MLFLOW_TRACKING_URI"] = previous


def build_nano_project(base: Path) -> NanoProject:
    """The nano project under ``base/nano-project`` (built on the first call)."""
    from tdcr_mdn.cli import evaluate, simulate, train
    from tdcr_mdn.training.sweep import start_parent, summarize

    root = base / "nano-project"
    uri = f"sqlite:///{root / 'mlflow.db'}"
    done = root / "built.json"
    if done.is_file():
        state = json.loads(done.read_text())
        return NanoProject(root, uri, state["sweep"], state["evaluation"])
    root.mkdir(parents=True, exist_ok=True)
    project = NanoProject(root, uri, {}, {})
    with tracking_env(uri):
        simulate.run(
            compose_config(
                "simulate",
                "data=nano",
                f"paths.root_dir={root}",
                f"tracking.uri={uri}",
                "progress=false",
            )
        )
        cfg = project.compose("train")
        parent = start_parent(cfg, TRAIN_FAST, {"model.n_components": "1,2"})
        for k in (1, 2):
            train.run(project.compose("train", f"model.n_components={k}"), parent=parent)
        sweep = summarize(cfg, parent)
        evaluation = evaluate.run(project.compose("evaluate"))
    done.write_text(json.dumps({"sweep": sweep, "evaluation": evaluation}, default=str))
    return NanoProject(root, uri, sweep, evaluation)
