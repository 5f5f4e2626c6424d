"""Constants and robot builders shared by the robot tests."""

from __future__ import annotations

import math

from omegaconf import OmegaConf

from tdcr_mdn.robot import Tendon, TendonRobot
from tests.helpers.paths import ROBOT_YAML

L = 0.2
RADIUS = 0.003
E = 91e6
NU = 0.3
OFFSET = 0.008
AREA = math.pi * RADIUS**2
INERTIA = math.pi * RADIUS**4 / 4.0
EI = E * INERTIA
EA = E * AREA


def robot_cfg(file=ROBOT_YAML, **overrides):
    """A robot's YAML values (``file``: the reference robot's ``conf/robot/tdcr_4tendon.yaml``)
    without its defaults list, not checked by the schema yet, with dotted-key overrides,
    e.g. ``gravity=None``: a bad value fails where the robot is built."""
    cfg = OmegaConf.load(file)
    cfg.pop("defaults")
    for key, value in overrides.items():
        OmegaConf.update(cfg, key, value, merge=False)
    return cfg


def straight_robot(n_nodes: int = 19, angles=(0.0,), **kwargs) -> TendonRobot:
    """A weightless robot with straight tendons at ``angles`` (rad), no disks."""
    return TendonRobot(
        length=L,
        backbone_radius=RADIUS,
        youngs_modulus=E,
        poisson_ratio=NU,
        tendons=[Tendon(offset=OFFSET, angle=a) for a in angles],
        n_nodes=n_nodes,
        **kwargs,
    )
