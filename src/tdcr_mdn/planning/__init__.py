"""Planning under shape uncertainty: environments, the mixture collision bound, PRM, BO."""

from tdcr_mdn.planning.bound import (
    collision_bound,
    component_bounds,
    monte_carlo_collision_probability,
    trajectory_bound,
)
from tdcr_mdn.planning.cavity import make_cavity
from tdcr_mdn.planning.environment import Environment, base_pose_matrix, load_environment

__all__ = [
    "Environment",
    "base_pose_matrix",
    "collision_bound",
    "component_bounds",
    "load_environment",
    "make_cavity",
    "monte_carlo_collision_probability",
    "trajectory_bound",
]
