"""Planning under shape uncertainty: environments, tasks, the point bound, PRM, BO,
validation (Monte Carlo and the simulated robot)."""

from tdcr_mdn.planning.bound import (
    component_bounds,
    monte_carlo_point_probability,
    point_bound,
    trajectory_point_bound,
)
from tdcr_mdn.planning.cavity import make_cavity
from tdcr_mdn.planning.environment import Environment, base_pose_matrix, load_environment
from tdcr_mdn.planning.optimize import OptimizationResult, optimize_trajectory
from tdcr_mdn.planning.prm import MixtureValidity, PlannedPath, StateValidity, plan_prm
from tdcr_mdn.planning.tasks import Task, check_tasks, generate_tasks, load_tasks
from tdcr_mdn.planning.validation import RolloutResult, monte_carlo_check, simulate_rollouts

__all__ = [
    "Environment",
    "MixtureValidity",
    "OptimizationResult",
    "PlannedPath",
    "RolloutResult",
    "StateValidity",
    "Task",
    "base_pose_matrix",
    "check_tasks",
    "component_bounds",
    "generate_tasks",
    "load_environment",
    "load_tasks",
    "make_cavity",
    "monte_carlo_check",
    "monte_carlo_point_probability",
    "optimize_trajectory",
    "plan_prm",
    "point_bound",
    "simulate_rollouts",
    "trajectory_point_bound",
]
