"""The command lines: thin Hydra apps (``@hydra.main`` -> ``run(cfg)``), one per stage.

Importing this package registers every config schema in Hydra's ConfigStore (see
``tdcr_mdn.config``), so compose configs after ``import tdcr_mdn.cli``. ``CONF_DIR`` is the
repository's ``conf/`` (the package is installed with ``pip install -e .`` from a clone);
entry points pass it to ``@hydra.main`` as an absolute path, because a relative
``config_path`` is resolved against the package when a console script starts.
"""

from pathlib import Path

from hydra.core.config_store import ConfigStore

from tdcr_mdn.config import CheckpointConfig, PathsConfig, TrackingConfig

# schema imports: robot, sim, data (one line each, below)
from tdcr_mdn.robot.config import RobotSpec
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tdcr_mdn.sim.protocol import ProtocolConfig
from tdcr_mdn.sim.sensor import SensorConfig

# schema imports: evaluation
from tdcr_mdn.evaluation.settings import EvaluationSettings
# schema imports: planning
from tdcr_mdn.planning.figures import FigureSettings
from tdcr_mdn.planning.tasks import TaskSetConfig
from tdcr_mdn.planning.validation import ValidationSettings

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
"""Absolute path of the repository's ``conf/`` folder."""

# (group, schema): conf/<group>/*.yaml extend "<group>/schema"; "schema/<name>" are the
# schemas of blocks inside primary configs (``- /schema/checkpoint@checkpoint``).
SCHEMAS: list[tuple[str, type]] = [
    ("paths", PathsConfig),
    ("tracking", TrackingConfig),
    ("schema/checkpoint", CheckpointConfig),
    # robot, sim, data
    ("robot", RobotSpec),
    ("uncertainty", HysteresisConfig),
    ("sensor", SensorConfig),
    ("data", ProtocolConfig),
    # evaluation
    ("schema/metrics", EvaluationSettings),
    # planning
    ("schema/validation", ValidationSettings),
    ("schema/tasks", TaskSetConfig),
    ("schema/figures", FigureSettings),
]


def register_configs() -> None:
    """Store every schema of ``SCHEMAS`` in Hydra's ConfigStore (idempotent)."""
    store = ConfigStore.instance()
    for group, schema in SCHEMAS:
        if group.startswith("schema/"):
            store.store(group="schema", name=group.removeprefix("schema/"), node=schema)
        else:
            store.store(group=group, name="schema", node=schema)


register_configs()
