"""The planner's rule on the robot: the tension limit, the training support, the nominal
body along motions, the endpoints' clearance against the hysteresis spread."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.distance import cdist

from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.risk_validation import body_clearance
from tdcr_mdn.planning.validity import RobotValidity, TrainingSupport, endpoint_spread
from tests.helpers.risk import gaussian_risk

# Bending toward the sphere on +x with tendon 0 (at 0 degrees), turned aside by tendon 1 or
# 2 (at 120 and 240 degrees): either side is clear; half-way the two side pulls cancel
# sideways and the body bends onto the sphere.
LEFT = np.array([0.02, 0.015, 0.0, 0.0])
RIGHT = np.array([0.02, 0.0, 0.015, 0.0])
OVER_LIMIT = np.array([0.04, 0.04, 0.0, 0.0])


pytestmark = pytest.mark.usefixtures("one_thread")


def test_the_scene_is_what_the_tests_assume(robot, obstacle_env) -> None:
    clearance = body_clearance(robot, obstacle_env, np.stack([LEFT, RIGHT, 0.5 * (LEFT + RIGHT)]))
    assert clearance[0] > 5e-3 and clearance[1] > 5e-3 and clearance[2] < 0
    sol = robot.solve_displacements(OVER_LIMIT[None], check_limits=False)
    assert bool(sol.converged[0]) and not bool(sol.within_limits[0])
    assert np.isnan(body_clearance(robot, obstacle_env, OVER_LIMIT[None])[0])


def test_states_are_valid_where_the_nominal_body_keeps_the_clearance(robot, obstacle_env) -> None:
    rule = RobotValidity(robot, obstacle_env, clearance=2e-3)
    rng = np.random.default_rng(0)
    d = rng.uniform([0.0, 0.0, 0.0, 0.0], [0.02, 0.02, 0.005, 0.02], (60, 4))
    clearance = body_clearance(robot, obstacle_env, d)
    valid = rule.states_valid(d)
    # the body mesh's vertices and edges against the exact vertex clearances: they agree
    # wherever the clearance is not within a hair of the margin
    decided = np.isnan(clearance) | (np.abs(clearance - 2e-3) > 2e-4)
    expected = np.nan_to_num(clearance, nan=-1.0) >= 2e-3
    np.testing.assert_array_equal(valid[decided], expected[decided])
    assert valid.any() and (~valid).any()
    assert rule.states_valid(np.stack([LEFT, RIGHT])).all()
    assert not rule.states_valid(OVER_LIMIT[None])[0]  # over the tension limit: never valid
    tight = rule.states_valid(np.stack([LEFT, RIGHT]), clearance=0.05)
    assert not tight.any()  # a larger clearance asked of the same states


def test_a_motion_through_the_obstacle_is_invalid_though_its_ends_are_clear(
    robot, obstacle_env
) -> None:
    rule = RobotValidity(robot, obstacle_env, clearance=1e-3)
    assert rule.states_valid(np.stack([LEFT, RIGHT])).all()
    assert not rule.motion_valid(LEFT, RIGHT)
    away = np.array([0.0, 0.01, 0.0, 0.0])  # both ends bend away from the sphere
    assert rule.motion_valid(LEFT, away) and rule.n_states > 0
    # The coarse check alone would pass a motion whose coarse states miss a thin contact:
    # the dense motion then decides (the body moves at most max_body_step between states)
    coarse_only = RobotValidity(robot, obstacle_env, clearance=1e-3, coarse_step=1.0)
    assert not coarse_only.motion_valid(LEFT, RIGHT)


def test_the_training_support_is_a_radius_around_the_captures(robot, obstacle_env) -> None:
    rng = np.random.default_rng(1)
    captures = rng.uniform(0.0, 0.01, (200, 4))
    support = TrainingSupport.from_configurations(captures, quantile=0.9, scale=1.5)
    gaps = cdist(captures, captures)
    np.fill_diagonal(gaps, np.inf)
    assert support.radius == pytest.approx(1.5 * np.quantile(gaps.min(axis=1), 0.9))
    queries = rng.uniform(-0.01, 0.03, (300, 4))
    nearest = cdist(queries, captures).min(axis=1)
    np.testing.assert_allclose(support.distance(queries), nearest)
    np.testing.assert_array_equal(support.contains(queries), nearest <= support.radius)
    rule = RobotValidity(robot, obstacle_env, clearance=1e-3, support=support)
    inside = captures[:3]
    assert rule.states_valid(inside).all()
    assert not rule.states_valid(LEFT[None])[0]  # clear, but >= 10 mm from every capture
    assert RobotValidity(robot, obstacle_env, clearance=1e-3).states_valid(LEFT[None])[0]
    with pytest.raises(ValueError, match=r"radius=0\.0 must be > 0"):
        TrainingSupport(captures, 0.0)
    with pytest.raises(ValueError, match=r"expected \[N >= 2, T\] finite"):
        TrainingSupport(captures[:1], 1e-3)
    with pytest.raises(ValueError, match="configurations: expected"):
        support.distance(np.zeros((2, 3)))


def test_endpoint_spread_is_the_first_order_spread_of_the_exact_bodies(robot) -> None:
    risk = gaussian_risk(robot, sigma=3e-4)
    d = np.stack([LEFT, RIGHT, np.array([0.005, 0.0, 0.002, 0.0])])
    spread = endpoint_spread(risk, d, n_samples=400, quantile=0.9, seed=3)
    # the same realisations pushed through the exact kinematics
    rng = np.random.default_rng(3)
    uniforms, normals = rng.random(400), rng.standard_normal((400, 4))
    member = risk.actuation.members[0]
    for w in range(len(d)):
        offsets = member.sample_offsets(d[w : w + 1], uniforms, normals, None)[:, 0]
        nominal = np.asarray(robot.body_vertices(robot.solve_displacements(d[w : w + 1])))[0]
        exact = np.asarray(robot.body_vertices(robot.solve_displacements(d[w] + offsets)))
        largest = np.linalg.norm(exact - nominal, axis=-1).max(axis=-1)
        assert spread[w] == pytest.approx(np.quantile(largest, 0.9), rel=0.05)
    wider = endpoint_spread(gaussian_risk(robot, sigma=6e-4), d, n_samples=400, quantile=0.9)
    np.testing.assert_allclose(wider, 2 * spread, rtol=0.15)


def test_endpoints_keep_a_clearance_larger_than_their_spread(robot, obstacle_env) -> None:
    clearance = body_clearance(robot, obstacle_env, LEFT[None])[0]  # about 6.5 mm
    calm = RobotValidity(robot, obstacle_env, clearance=1e-3, risk=gaussian_risk(robot, sigma=1e-5))
    assert calm.endpoints_valid(LEFT[None])[0]
    shaky_risk = gaussian_risk(robot, sigma=2e-3)
    spread = endpoint_spread(shaky_risk, LEFT[None])[0]
    assert spread > clearance  # the premise: this robot strays further than the gap
    shaky = RobotValidity(robot, obstacle_env, clearance=1e-3, risk=shaky_risk)
    assert shaky.states_valid(LEFT[None])[0] and not shaky.endpoints_valid(LEFT[None])[0]
    strict = RobotValidity(robot, obstacle_env, clearance=1e-3, endpoint_clearance=0.02)
    assert not strict.endpoints_valid(LEFT[None])[0]  # no risk model: the fixed clearance
    got_clearance, got_spread = shaky.endpoint_margins(LEFT[None])
    assert got_clearance[0] == pytest.approx(clearance) and got_spread[0] == pytest.approx(spread)
    assert np.isnan(strict.endpoint_margins(LEFT[None])[1][0])


def test_bad_settings_name_the_field(robot, obstacle_env) -> None:
    with pytest.raises(ValueError, match=r"validity\.clearance=-0\.001: must be >= 0"):
        RobotValidity(robot, obstacle_env, clearance=-1e-3)
    with pytest.raises(ValueError, match=r"validity\.max_body_step=0\.0: must be > 0"):
        RobotValidity(robot, obstacle_env, max_body_step=0.0)
    with pytest.raises(TypeError, match="unexpected keyword argument 'resolution'"):
        RobotValidity.from_settings(
            robot, obstacle_env, None, gaussian_risk(robot), {"resolution": 1}
        )


def test_a_body_through_a_sheet_has_no_positive_clearance(robot) -> None:
    """Under ``soup`` a vertex has no side: a body that passed through a surface must not
    read its vertices' distances as its clearance."""

    def sheet(height):
        box = trimesh.creation.box(extents=[0.3, 0.3, 1e-3])
        box.apply_translation([0.0, 0.0, height])
        return Environment(box, free_space="soup")

    straight = np.zeros((1, 4))
    through = body_clearance(robot, sheet(0.1), straight)[0]  # the robot is 0.2 m long
    above = body_clearance(robot, sheet(0.3), straight)[0]
    assert through == -np.inf
    assert 0.09 < above < 0.11
