"""The optimiser's objectives: P_robot on common random numbers equals the risk model's
estimate, replaced waypoints score as whole new paths, and the baselines' budgets."""

from __future__ import annotations

import numpy as np
import pytest

from tdcr_mdn.planning.bound import trajectory_point_bound
from tdcr_mdn.planning.objectives import PointBoundObjective, RobotRiskObjective
from tdcr_mdn.planning.optimize import optimize_trajectory
from tdcr_mdn.planning.prm import StateValidity
from tdcr_mdn.planning.risk import RiskModel
from tdcr_mdn.planning.risk_validation import body_clearance
from tests.helpers.risk import gaussian_actuation, gaussian_risk

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def path(robot, obstacle_env) -> np.ndarray:
    """Five waypoints sweeping sideways past the sphere, 1-3 mm from it."""
    for pull in np.linspace(0.0, 0.03, 61):
        d = np.array([pull, 0.0, 0.0, 0.0])
        if body_clearance(robot, obstacle_env, d[None])[0] < 2e-3:
            return np.linspace(
                d + np.array([0, 0.0, 0.004, 0]), d + np.array([0, 0.004, 0.0, 0]), 5
            )
    raise AssertionError("no pull brings the body near the sphere")


@pytest.mark.parametrize("memory_width", [None, 5e-4])
def test_the_objective_is_the_risk_models_estimate_on_the_same_numbers(
    robot, obstacle_env, path, memory_width
) -> None:
    member = gaussian_actuation(8e-4, memory_width=memory_width)
    risk = RiskModel(member, robot)
    objective = RobotRiskObjective(risk, obstacle_env, clearance=5e-4, n_samples=300, seed=11)
    score = objective.evaluate(path)
    estimate = risk.collision_probability(
        path, obstacle_env, clearance=5e-4, n_samples=300, seed=11
    )
    assert 0.01 < estimate.p < 0.99  # the premise: some realisations collide, some do not
    assert score.total == estimate.p
    # the first collisions met per motion add up to every colliding realisation
    assert score.values.sum() == round(estimate.p * 300) and len(score.weights) == len(path)
    other = RobotRiskObjective(risk, obstacle_env, clearance=5e-4, n_samples=300, seed=12)
    assert other.evaluate(path).total == (
        risk.collision_probability(path, obstacle_env, clearance=5e-4, n_samples=300, seed=12).p
    )


def test_replaced_waypoints_score_as_the_whole_new_paths(robot, obstacle_env, path) -> None:
    risk = gaussian_risk(robot, sigma=8e-4, memory_width=5e-4)
    objective = RobotRiskObjective(risk, obstacle_env, n_samples=200, seed=2)
    score = objective.evaluate(path)
    candidates = path[2] + np.array(
        [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.003], [-0.003, 0, 0, 0]]
    )
    scores = objective.replaced(path, score, 2, candidates)
    fresh = RobotRiskObjective(risk, obstacle_env, n_samples=200, seed=2)  # no cached segments
    for c, s in zip(candidates, scores, strict=True):
        trial = path.copy()
        trial[2] = c
        assert s.total == fresh.evaluate(trial).total
    assert scores[0].total == score.total
    moved = path.copy()
    moved[2] = candidates[2]
    objective.accept(moved, 2, candidates[2])
    assert objective.evaluate(moved).total == scores[2].total
    assert objective.surrogate_key(path, 2) != objective.surrogate_key(moved, 1)


def test_the_point_bound_objective_is_the_papers_trajectory_form() -> None:
    def bounds(d):
        return 0.1 * np.atleast_2d(d)[:, 0]

    objective = PointBoundObjective(bounds)
    path = np.array([[0.1, 0.0], [0.5, 0.0], [0.3, 0.0], [0.2, 0.0]])
    score = objective.evaluate(path)
    assert score.total == pytest.approx(trajectory_point_bound(bounds(path)))
    assert score.total == pytest.approx(1 - np.prod(1 - bounds(path)))
    (replaced,) = objective.replaced(path, score, 1, np.array([[0.0, 0.0]]))
    assert replaced.values[1] == 0.0 and replaced.total < score.total
    assert objective.surrogate_key(path, 1) is None and objective.surrogate_value(score, 2) == 0.03


def _planted(d):
    d = np.atleast_2d(d)
    return 0.2 * np.exp(-np.sum((d - 0.5) ** 2, axis=1) / (2 * 0.15**2))


class _Counting:
    """A point-bound objective that counts the configurations it scores."""

    def __init__(self):
        self.calls = 0

    def __call__(self, d):
        self.calls += len(np.atleast_2d(d))
        return _planted(d)


EVERYWHERE = StateValidity(lambda d: np.ones(len(d), dtype=bool), resolution=0.01)
STRAIGHT = np.linspace([0.1, 0.5], [0.9, 0.5], 7)


def _optimize(objective, method, **kwargs):
    """The planted problem, every configuration valid, 40 candidates per iteration."""
    return optimize_trajectory(
        STRAIGHT,
        objective=objective,
        validity=EVERYWHERE,
        lower=np.zeros(2),
        upper=np.ones(2),
        n_candidates=40,
        radius=0.1,
        method=method,
        **kwargs,
    )


def test_exhaustive_evaluates_every_candidate_and_bo_and_random_one_each() -> None:
    results = {}
    for method, per_iteration in (
        ("bo", None),
        ("random", None),
        ("exhaustive", 20),
        ("exhaustive", None),
    ):
        counting = _Counting()
        result = _optimize(
            counting, method, n_iterations=5, exhaustive_candidates=per_iteration, seed=4
        )
        assert counting.calls == len(STRAIGHT) + result.n_evaluations  # the initial scoring
        assert np.all(np.diff(result.history) <= 0) and len(result.history) == 6
        results[method, per_iteration] = result
    assert results["bo", None].n_evaluations == results["random", None].n_evaluations == 5
    assert results["exhaustive", 20].n_evaluations == 5 * 20
    assert results["exhaustive", None].n_evaluations == 5 * 40  # every candidate is valid
    # with every candidate scored the best is taken: never above a one-candidate method
    assert results["exhaustive", None].final <= results["random", None].final


def test_an_evaluation_budget_holds_every_method_to_the_same_count() -> None:
    counts = {}
    for method in ("bo", "random", "exhaustive"):
        result = _optimize(
            _planted, method, n_iterations=50, exhaustive_candidates=4, max_evaluations=10, seed=5
        )
        counts[method] = (result.n_evaluations, len(result.history) - 1)
    # bo and random: one evaluation per iteration; exhaustive: 4 + 4 + the 2 left
    assert counts == {"bo": (10, 10), "random": (10, 10), "exhaustive": (10, 3)}
    with pytest.raises(ValueError, match=r"max_evaluations=0: must be >= 1"):
        _optimize(_planted, "bo", max_evaluations=0)
