"""Hydra callbacks of the command lines: the one that turns a multirun of ``tdcr-train`` into
one MLflow sweep.

``conf/train.yaml`` installs it (``hydra.callbacks.sweep``). It opens the parent run
before the jobs start and writes the sweep summary after they have finished. The parent
travels to the jobs (also to joblib worker processes, which inherit the environment) in
the ``TDCR_SWEEP_PARENT`` environment variable; ``parent_of_job`` reads it back.
"""

from __future__ import annotations

import os
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.training.sweep import ParentRun, start_parent, summarize

PARENT_ENV = "TDCR_SWEEP_PARENT"


class SweepCallback(Callback):
    """Opens the MLflow parent before a multirun's jobs and summarises after them."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        overrides = list(OmegaConf.select(config, "hydra.overrides.task", default=[]) or [])
        params = OmegaConf.select(config, "hydra.sweeper.params", default=None)
        params = OmegaConf.to_container(params) if params is not None else None
        parent = start_parent(config, overrides, params)
        os.environ[PARENT_ENV] = parent.to_json()

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        text = os.environ.pop(PARENT_ENV, None)
        if text is None:
            return
        summarize(config, ParentRun.from_json(text))


def parent_of_job() -> ParentRun | None:
    """The parent a multirun's callback handed to this job process (None outside one)."""
    text = os.environ.get(PARENT_ENV)
    return ParentRun.from_json(text) if text else None
