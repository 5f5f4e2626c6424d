"""The command lines: thin Hydra apps (``@hydra.main`` -> ``run(cfg)``), one per stage.

Each app registers the schemas of the config groups it composes in Hydra's ConfigStore
(``register_configs``) when it is imported: a group file extends ``<group>/schema``, a block
of a primary config ``schema/<name>`` (see ``tdcr_mdn.config``). To compose any config
outside an app (tests, notebooks), ``import tdcr_mdn.cli.schemas`` first.

Each app's ``--help`` (``conf/hydra/help/<app>.yaml`` and the template of
``conf/hydra/default.yaml``) lists only the config groups that app composes:
:func:`config_groups_help`, the resolver ``${tdcr_config_groups:}``.

``CONF_DIR`` is the repository's ``conf/`` (the package is installed with ``pip install -e
.`` from a clone); apps pass it to ``@hydra.main`` as an absolute path, because a relative
``config_path`` is resolved against the package when a console script starts.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.config import CheckpointConfig, PathsConfig, TrackingConfig
from tdcr_mdn.io import exclusive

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


@contextlib.contextmanager
def one_run_at_a_time(output: str | os.PathLike[str], stage: str) -> Iterator[None]:
    """Hold the lock ``<output>.lock`` for the block: a second run of ``stage`` on the same
    outputs waits (saying so on stderr, naming the first run's pid) until the first has
    finished, so two runs never write one folder or one MLflow run at the same time."""
    output = Path(output)
    lock = output.with_name(output.name + ".lock")

    def waiting(message: str) -> None:
        print(f"{stage}: {message}", file=sys.stderr, flush=True)

    with exclusive(lock, f"{stage} output {output}", wait=True, on_wait=waiting):
        yield


def config_groups_help(*, _root_: DictConfig) -> str:
    """The config groups an app's composed config chose from (``hydra.runtime.choices``,
    Hydra's own groups left out), one line each: ``group: option, option*, ...`` with the
    current choice starred and the options of ``conf/<group>/``. Hydra's ``$APP_CONFIG_GROUPS``
    would list every group of ``conf/``, the other apps' included."""
    choices = OmegaConf.select(_root_, "hydra.runtime.choices", default=None) or {}
    lines = []
    for key, choice in sorted(choices.items()):
        group = str(key).split("@")[0]
        if group == "hydra" or group.startswith("hydra/"):
            continue
        options = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))
        shown = ", ".join(f"{o}*" if o == choice else o for o in options)
        lines.append(f"{key}: {shown}" + ("" if choice is not None else "  (none chosen)"))
    return "\n".join(lines) + "\n"


OmegaConf.register_new_resolver("tdcr_config_groups", config_groups_help, replace=True)

# the blocks every app composes
register_configs({"checkpoint": CheckpointConfig}, paths=PathsConfig, tracking=TrackingConfig)
