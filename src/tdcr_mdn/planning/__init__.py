"""Planning under shape uncertainty: environments, tasks, the paper's point bound, the robot's
collision probability, PRM, BO, validation (Monte Carlo and the simulated robot).

Two quantities, never to be confused: :func:`point_bound` (the paper's upper bound on the
probability that ONE point drawn from the predicted mixture is not free) and
:meth:`RiskModel.collision_probability` (``P_robot``: the probability that the robot's
body comes within a clearance of the environment somewhere along a commanded motion),
checked against :func:`simulated_collision_rate` (the simulated robot).
"""

from tdcr_mdn.planning.bound import (
    component_bounds,
    monte_carlo_point_probability,
    point_bound,
    trajectory_point_bound,
    trajectory_point_bound_sum,
)
from tdcr_mdn.planning.cavity import make_cavity, make_obstacle
from tdcr_mdn.planning.compare import paired_comparison
from tdcr_mdn.planning.environment import Environment, base_pose_matrix, load_environment
from tdcr_mdn.planning.objectives import PointBoundObjective, RobotRiskObjective
from tdcr_mdn.planning.optimize import OptimizationResult, optimize_trajectory
from tdcr_mdn.planning.prm import MixtureValidity, PlannedPath, StateValidity, plan_prm
from tdcr_mdn.planning.risk import RiskModel
from tdcr_mdn.planning.rollouts import densify_path, simulated_collision_rate
from tdcr_mdn.planning.search import SearchSettings
from tdcr_mdn.planning.stats import RateEstimate, clopper_pearson
from tdcr_mdn.planning.tasks import Task, check_tasks, generate_tasks, load_tasks
from tdcr_mdn.planning.validation import (
    MonteCarloCheck,
    RolloutResult,
    monte_carlo_check,
    pool_checks,
    simulate_rollouts,
)
from tdcr_mdn.planning.validity import RobotValidity, TrainingSupport, endpoint_spread

__all__ = [
    "Environment",
    "MixtureValidity",
    "MonteCarloCheck",
    "OptimizationResult",
    "PlannedPath",
    "PointBoundObjective",
    "RateEstimate",
    "RiskModel",
    "RobotRiskObjective",
    "RobotValidity",
    "RolloutResult",
    "SearchSettings",
    "StateValidity",
    "Task",
    "TrainingSupport",
    "base_pose_matrix",
    "check_tasks",
    "clopper_pearson",
    "component_bounds",
    "densify_path",
    "endpoint_spread",
    "generate_tasks",
    "load_environment",
    "load_tasks",
    "make_cavity",
    "make_obstacle",
    "monte_carlo_check",
    "monte_carlo_point_probability",
    "optimize_trajectory",
    "paired_comparison",
    "plan_prm",
    "point_bound",
    "pool_checks",
    "simulate_rollouts",
    "simulated_collision_rate",
    "trajectory_point_bound",
    "trajectory_point_bound_sum",
]
