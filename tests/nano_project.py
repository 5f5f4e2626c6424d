"""A whole nano project for the evaluation and notebook tests: data, a K sweep, an evaluation.

Built once per test session (``build_nano_project`` caches it under pytest's base temp
folder) with the entry points' own ``run(cfg)`` functions and a temporary SQLite MLflow
store: ``data/nano/{train,test}``, ``tdcr-train`` sweep over K = 1, 2 (two epochs, parent
run, children, registry), and ``tdcr-evaluate`` of the selected model (``reports/eval.json``).

The data set is the models package's closed-form toy arcs, not ``tdcr-simulate``: the
simulator needs ``TendonRobot.body_faces`` (not there yet), and ``tdcr-train`` cannot yet
reload a checkpoint whose robot config is nested (Hydra's ``instantiate`` hands it to the
network as a DictConfig, which ``torch.load(weights_only=True)`` refuses), so the toy data
carries a flat robot record and this evaluation runs without the physics baselines (they are
tested on their own in ``tests/test_evaluate.py`` and ``tests/evaluation``).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
NANO_ROBOT = {"name": "toy_arc", "n_tendons": 4}
TRAIN_FAST = [
    "data=nano",
    "trainer.max_epochs=2",
    "datamodule.batch_size=8",
    "datamodule.points_per_config=64",
    "datamodule.eval_points_per_config=64",
    "model.width=16",
    "model.depth=1",
    "n_figure_configs=1",
    "sweep=n_components",
    "sweep_name=n_components",
    "registry.name=tdcr-mdn-nano",
]
# evaluation knobs that keep a nano evaluation to seconds
EVAL_FAST = [
    "data=nano",
    "metrics.hdr_samples=1024",
    "metrics.oracle_points=200",
    "metrics.tube_fit_configurations=16",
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


def compose_config(config_name: str, *overrides: str) -> DictConfig:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name, overrides=list(overrides))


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
    from tdcr_mdn import evaluate, train
    from tdcr_mdn.models.sweep import start_parent, summarize
    from tdcr_mdn.models.toy import write_toy_dataset

    root = base / "nano-project"
    uri = f"sqlite:///{root / 'mlflow.db'}"
    done = root / "built.json"
    if done.is_file():
        state = json.loads(done.read_text())
        return NanoProject(root, uri, state["sweep"], state["evaluation"])
    root.mkdir(parents=True, exist_ok=True)
    write_toy_dataset(
        root / "data" / "nano", n_train=24, n_test=6, robot=NANO_ROBOT, points_per_config=400
    )
    project = NanoProject(root, uri, {}, {})
    with tracking_env(uri):
        cfg = project.compose("train")
        parent = start_parent(cfg, TRAIN_FAST, {"model.n_components": "1,2"})
        for k in (1, 2):
            train.run(project.compose("train", f"model.n_components={k}"), parent=parent)
        sweep = summarize(cfg, parent)
        evaluation = evaluate.run(project.compose("evaluate", "metrics.baselines=[]"))
    done.write_text(json.dumps({"sweep": sweep, "evaluation": evaluation}, default=str))
    return NanoProject(root, uri, sweep, evaluation)
