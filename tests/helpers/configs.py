"""Compose the project's Hydra configs in tests (the schemas are registered by tdcr_mdn.cli)."""

from __future__ import annotations

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

import tdcr_mdn.cli.schemas  # noqa: F401  (registers the config schemas)
from tests.helpers.paths import CONF_DIR

# a tiny MDN on the nano data set: seconds per job
TINY_TRAINING = [
    "data=nano",
    "datamodule.batch_size=8",
    "datamodule.points_per_config=64",
    "datamodule.eval_points_per_config=64",
    "model.width=16",
    "model.depth=1",
    "n_figure_configs=1",
]


def compose_config(config_name: str, *overrides: str, hydra: bool = False) -> DictConfig:
    """The primary config ``conf/<config_name>.yaml`` with ``overrides``; ``hydra=True``
    keeps the ``hydra`` node (sweeper params, callbacks)."""
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name, overrides=list(overrides), return_hydra_config=hydra)
