"""Planning under shape uncertainty: environments, the mixture collision bound, PRM, BO."""

from tdcr_mdn.planning.cavity import make_cavity
from tdcr_mdn.planning.environment import Environment, base_pose_matrix, load_environment

__all__ = ["Environment", "base_pose_matrix", "load_environment", "make_cavity"]
