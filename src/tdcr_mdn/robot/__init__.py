"""Tendon-driven continuum robot: routing, Cosserat-rod statics, body geometry.

from tdcr_mdn.robot import TendonRobot, Tendon, RodSolution
robot = TendonRobot.from_config(cfg.robot)
sol = robot.solve_displacements(d)      # d [B, T] m -> sol.positions [B, S, 3] m
"""

from tdcr_mdn.robot.config import Disks, RobotConfig, RobotSpec, SolverSettings
from tdcr_mdn.robot.robot import RodSolution, TendonRobot
from tdcr_mdn.robot.routing import Tendon

__all__ = [
    "Disks",
    "RobotConfig",
    "RobotSpec",
    "RodSolution",
    "SolverSettings",
    "Tendon",
    "TendonRobot",
]
