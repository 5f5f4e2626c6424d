"""The command lines: thin Hydra apps (``@hydra.main`` -> ``run(cfg)``), one per stage.

Each app registers the schemas of the config groups it composes in Hydra's ConfigStore
(``register_configs``) when it is imported: a group file extends ``<group>/schema``, a block
of a primary config ``schema/<name>`` (see ``tdcr_mdn.config``). To compose any config
outside an app (tests, notebooks), ``import tdcr_mdn.cli.schemas`` first.

``CONF_DIR`` is the repository's ``conf/`` (the package is installed with ``pip install -e
.`` from a clone); apps pass it to ``@hydra.main`` as an absolute path, because a relative
``config_path`` is resolved against the package when a console script starts.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from hydra.core.config_store import ConfigStore

from tdcr_mdn.config import CheckpointConfig, PathsConfig, TrackingConfig

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
"""Absolute path of the repository's ``conf/`` folder."""


def register_configs(blocks: Mapping[str, type] | None = None, **groups: type) -> None:
    """Store schemas in Hydra's ConfigStore (idempotent).

    ``robot=RobotSpec`` becomes ``robot/schema``, which ``conf/robot/*.yaml`` extend;
    ``blocks={"metrics": EvaluationSettings}`` becomes ``schema/metrics``, which a primary
    config puts under a key (``- /schema/metrics@metrics``).
    """
    store = ConfigStore.instance()
    for group, schema in groups.items():
        store.store(group=group, name="schema", node=schema)
    for name, schema in (blocks or {}).items():
        store.store(group="schema", name=name, node=schema)


# the blocks every app composes
register_configs({"checkpoint": CheckpointConfig}, paths=PathsConfig, tracking=TrackingConfig)
