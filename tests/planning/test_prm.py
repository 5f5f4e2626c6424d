"""PRM in displacement space: finds a path exactly when one exists; validity rules."""

import itertools

import numpy as np
import pytest
import trimesh

from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.prm import MixtureValidity, StateValidity, interpolate_motion, plan_prm

LOWER, UPPER = np.zeros(2), np.ones(2)
START, GOAL = np.array([0.1, 0.5]), np.array([0.9, 0.5])


def _wall(gap: bool) -> StateValidity:
    """A wall at 0.45 < x < 0.55; with a gap 0.85 < y < 0.95."""

    def states(d):
        in_wall = (d[:, 0] > 0.45) & (d[:, 0] < 0.55)
        in_gap = (d[:, 1] > 0.85) & (d[:, 1] < 0.95) if gap else np.zeros(len(d), bool)
        return ~in_wall | in_gap

    return StateValidity(states, resolution=0.005)


def test_prm_finds_a_path_through_the_gap_and_every_edge_is_valid():
    validity = _wall(gap=True)
    assert not validity.motion_valid(START, GOAL)  # the straight line collides
    result = plan_prm(START, GOAL, lower=LOWER, upper=UPPER, validity=validity, time_limit=10.0)
    assert result.solved, result.status
    path = result.waypoints
    np.testing.assert_allclose(path[0], START)
    np.testing.assert_allclose(path[-1], GOAL)
    assert validity.states_valid(path).all()
    assert all(validity.motion_valid(a, b) for a, b in itertools.pairwise(path))
    assert result.roadmap_vertices >= 2


def test_prm_reports_no_path_when_none_exists():
    result = plan_prm(
        START, GOAL, lower=LOWER, upper=UPPER, validity=_wall(gap=False), time_limit=0.5
    )
    assert not result.solved
    assert result.waypoints.shape == (0, 2)


def test_prm_simplify_and_interpolate():
    result = plan_prm(
        START,
        GOAL,
        lower=LOWER,
        upper=UPPER,
        validity=_wall(gap=True),
        time_limit=10.0,
        simplify=True,
        n_waypoints=30,
    )
    assert result.solved and result.simplified
    assert len(result.waypoints) >= 30
    assert _wall(gap=True).states_valid(result.waypoints).all()


def test_bad_tasks_raise_clear_errors():
    validity = _wall(gap=True)
    with pytest.raises(ValueError, match=r"start .* not valid"):
        plan_prm([0.5, 0.5], GOAL, lower=LOWER, upper=UPPER, validity=validity)
    with pytest.raises(ValueError, match="outside the displacement limits"):
        plan_prm(START, [1.5, 0.5], lower=LOWER, upper=UPPER, validity=validity)
    with pytest.raises(ValueError, match="planner"):
        plan_prm(START, GOAL, lower=LOWER, upper=UPPER, validity=validity, planner="RRT")
    with pytest.raises(ValueError, match="resolution"):
        interpolate_motion(START, GOAL, 0.0)


def test_mixture_validity_checks_clearance_and_crossing(point_predictor):
    # A thin wall (triangle soup) in the plane x = 0 for y < 0.05: means on both sides are
    # free, the motion across is not; going around the end of the wall is.
    wall = trimesh.Trimesh(
        [[0, -0.2, -0.1], [0, 0.05, -0.1], [0, 0.05, 0.2], [0, -0.2, 0.2]],
        [[0, 1, 2], [0, 2, 3]],
        process=False,
    )
    env = Environment(wall, free_space="soup")
    validity = MixtureValidity(point_predictor, env, clearance=0.005, resolution=0.01)
    left, right = np.array([0.3, 0.5]), np.array([0.7, 0.5])
    assert validity.states_valid(np.stack([left, right])).all()
    assert not validity.states_valid(np.array([[0.51, 0.5]]))[0]  # within the clearance
    assert not validity.motion_valid(left, right)
    assert validity.motion_valid(np.array([0.3, 0.9]), np.array([0.7, 0.9]))
    result = plan_prm(left, right, lower=LOWER, upper=UPPER, validity=validity, time_limit=10.0)
    assert result.solved
    assert all(
        validity.motion_valid(a, b)
        for a, b in zip(result.waypoints[:-1], result.waypoints[1:], strict=True)
    )


def test_errors_inside_validity_checks_surface_after_planning():
    calls = {"n": 0}

    def states(d):
        calls["n"] += 1
        if calls["n"] > 3:  # start and goal pass, then the model breaks
            raise RuntimeError("model exploded")
        return np.ones(len(d), dtype=bool)

    with pytest.raises(RuntimeError, match="model exploded"):
        plan_prm(
            START, GOAL, lower=LOWER, upper=UPPER, validity=StateValidity(states), time_limit=2.0
        )
