"""Planning under shape uncertainty: environments, the mixture collision bound, PRM, BO."""

from tdcr_mdn.planning.bound import (
    collision_bound,
    component_bounds,
    monte_carlo_collision_probability,
    trajectory_bound,
)
from tdcr_mdn.planning.cavity import make_cavity
from tdcr_mdn.planning.environment import Environment, base_pose_matrix, load_environment
from tdcr_mdn.planning.optimize import OptimizationResult, optimize_trajectory
from tdcr_mdn.planning.prm import MixtureValidity, PlannedPath, StateValidity, plan_prm

__all__ = [
    "Environment",
    "MixtureValidity",
    "OptimizationResult",
    "PlannedPath",
    "StateValidity",
    "base_pose_matrix",
    "collision_bound",
    "component_bounds",
    "load_environment",
    "make_cavity",
    "monte_carlo_collision_probability",
    "optimize_trajectory",
    "plan_prm",
    "trajectory_bound",
]
