"""The simulated robot's collision rate along a whole commanded motion (planning.rollouts)."""

import numpy as np
import pytest
import torch
import trimesh
from omegaconf import OmegaConf

from tdcr_mdn.config import build
from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.collider import BodyCollider
from tdcr_mdn.planning.rollouts import densify_path, simulate_motion, simulated_collision_rate
from tdcr_mdn.planning.validation import body_collisions, body_edges, simulate_rollouts
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tests.helpers.paths import CONF_DIR
from tests.helpers.robot_configs import robot_cfg

# Pulling tendon 0 (at 0 deg) bends the robot towards +x, tendon 1 towards 120 deg: this
# move between them sweeps the tip over about 9 cm, passing (0.039, 0.068, 0.171) halfway,
# where a ball of radius 15 mm sits; the waypoints' bodies are clear of it.
SWEEP = np.array([[0.013, 0.007, 0.0, 0.0], [0.007, 0.013, 0.0, 0.0]])
BALL = np.array([0.039, 0.068, 0.171])
AWAY = np.array([[0.0, 0.0, 0.02, 0.0], [0.0, 0.0, 0.01, 0.01]])  # towards 240 deg
# a short sweep near the +x side, for the uncertain robot (16 checked states)
NEAR = np.array([[0.0145, 0.0055, 0.0, 0.0], [0.0135, 0.0065, 0.0, 0.0]])


def _uncertainty(**overrides) -> HysteresisConfig:
    values = OmegaConf.load(CONF_DIR / "uncertainty" / "hysteresis.yaml")
    values.pop("defaults")
    return build(HysteresisConfig, {**values, **overrides}, field="uncertainty")


def _room(centre, radius: float) -> Environment:
    """A closed box around the robot with a ball obstacle inside."""
    box = trimesh.creation.box(extents=[0.6, 0.6, 0.6])
    box.apply_translation([0.0, 0.0, 0.1])
    ball = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    ball.apply_translation(centre)
    return Environment(trimesh.util.concatenate([box, ball]), free_space="cavity")


def _nominal_hits(robot, env, states, clearance=0.0):
    """Independent check: the nominal bodies at ``states`` through body_collisions."""
    sol = robot.solve_displacements(states)
    assert bool(sol.converged.all())
    return body_collisions(env, robot.body_vertices(sol), body_edges(robot.body_faces()), clearance)


@pytest.fixture(scope="module")
def robot() -> TendonRobot:
    return TendonRobot.from_config(robot_cfg())


@pytest.fixture(scope="module")
def room() -> Environment:
    return _room(BALL, 0.015)


@pytest.fixture(scope="module")
def near_room(robot) -> Environment:
    """A ball that the nominal body along NEAR passes 0.25 mm from (the hysteresis
    decides whether a rollout touches it)."""
    bodies = robot.body_vertices(robot.solve_displacements(densify_path(robot, NEAR)))
    tip = robot.solve_displacements(NEAR.mean(axis=0, keepdims=True)).tip_positions[0].numpy()
    outward = np.array([tip[0], tip[1], 0.0]) / np.hypot(tip[0], tip[1])
    radius, offset = 0.02, 0.025
    for _ in range(4):  # the gap follows the offset one to one: a few secant steps
        ball = Environment(
            trimesh.creation.icosphere(3, radius).apply_translation(tip + offset * outward),
            free_space="soup",
        )
        gap = min(ball.clearance(v).min() for v in bodies)
        offset += 2.5e-4 - gap
    return _room(tip + offset * outward, radius)


def test_deterministic_robot_is_checked_between_the_waypoints(robot, room):
    assert not _nominal_hits(robot, room, SWEEP).any()  # the waypoints alone are clear
    truth = simulated_collision_rate(robot, SWEEP, room, None)
    assert (truth.p, truth.n, truth.k, truth.n_unconverged) == (1.0, 1, 1, 0)
    # the same answer as the nominal body at every checked state, computed independently
    dense = densify_path(robot, SWEEP)
    hits = _nominal_hits(robot, room, dense)
    assert hits.any() and not hits[[0, -1]].any()
    clear = simulated_collision_rate(robot, AWAY, room, None)
    assert (clear.p, clear.n) == (0.0, 1)
    assert not _nominal_hits(robot, room, densify_path(robot, AWAY)).any()
    # a deterministic config is the deterministic robot
    none = build(HysteresisConfig, {"name": "none"}, field="uncertainty")
    assert simulated_collision_rate(robot, SWEEP, room, none, n_rollouts=5) == truth


@pytest.mark.parametrize("n_waypoints", [20, 40])
def test_deterministic_answer_does_not_depend_on_the_waypoints(robot, room, n_waypoints):
    for ends, expected in ((SWEEP, 1.0), (AWAY, 0.0)):
        path = np.linspace(ends[0], ends[1], n_waypoints)
        assert simulated_collision_rate(robot, path, room, None).p == expected


def test_densify_path_spacing(robot):
    path = np.array(
        [
            [0.0, 0.0, 0.0, 0.0],
            [0.015, 0.0, 0.005, 0.0],
            [0.015, 0.0, 0.005, 0.0],
            [0.0, 0.01, 0.0, 0.004],
        ]
    )
    for step in (1e-3, 4e-3):
        dense = densify_path(robot, path, max_body_step=step)
        # the waypoints are kept, in order, and every state lies on its segment
        rows = [int(np.flatnonzero((dense == w).all(axis=1))[0]) for w in path[[0, 1, 3]]]
        assert rows[0] == 0 and rows[-1] == len(dense) - 1 and rows == sorted(rows)
        body = robot.body_vertices(robot.solve_displacements(dense))
        moves = np.linalg.norm(np.diff(body, axis=0), axis=-1).max(axis=-1)
        assert moves.max() <= step
        # and not wastefully dense: most steps use over half the allowance
        assert np.median(moves[moves > 0]) > 0.5 * step
    assert len(densify_path(robot, path[:1])) == 1


def test_unconverged_rollouts_are_counted_apart(robot, room):
    stuck = TendonRobot.from_config(robot_cfg(**{"solver.max_iterations": 1}))
    short = np.array([[0.005, 0.0, 0.0, 0.0], [0.006, 0.0, 0.0, 0.0]])
    truth = simulated_collision_rate(stuck, short, room, _uncertainty(), n_rollouts=6)
    assert (truth.n, truth.k, truth.n_unconverged) == (0, 0, 6)
    assert np.isnan(truth.p) and (truth.lower, truth.upper) == (0.0, 1.0)
    nominal = simulated_collision_rate(stuck, short, room, None)
    assert (nominal.n, nominal.n_unconverged) == (0, 1)


class _Flaky(TendonRobot):
    """The reference robot, except that rollouts 0 and 1 fail to converge at the last
    checked state (its ``fail_at``-th warm-started solve: the rollouts' solves are warm
    started, the nominal ones are not)."""

    warm_solves = 0
    fail_at = 0

    def solve_displacements(self, displacements, init=None, **kwargs):
        sol = super().solve_displacements(displacements, init=init, **kwargs)
        if init is not None:
            self.warm_solves += 1
            if self.warm_solves == self.fail_at:
                sol.converged[:2] = False
                sol.positions[:2] = torch.nan
                sol.rotations[:2] = torch.nan
        return sol


def test_an_unconverged_rollout_is_never_collision_free_nor_colliding(robot, room):
    starts = np.full((5, 4), 0.01)
    for path, expected_k in ((SWEEP, 3), (AWAY, 0)):
        flaky = _Flaky.from_config(robot_cfg())
        flaky.fail_at = len(densify_path(robot, path))  # after SWEEP's rollouts collided
        truth = simulated_collision_rate(
            flaky, path, room, _uncertainty(), n_rollouts=5, starts=starts
        )
        assert (truth.n, truth.k, truth.n_unconverged) == (3, expected_k, 2)


def test_rollouts_match_the_waypoint_simulator_on_the_checked_states(robot, near_room):
    """With no trial noise and a known play state, the rollouts are deterministic: they
    must be simulate_rollouts (an independent loop) run over the start and the checked
    states, the start not checked."""
    config = _uncertainty(trial_noise_std=0.0, initial_state="centred")
    starts = np.array([[0.0, 0.0, 0.0, 0.0], [0.03, 0.0, 0.0, 0.02], [0.0, 0.02, 0.0, 0.0]])
    ours = simulate_motion(robot, NEAR, near_room, config, n_rollouts=3, starts=starts)
    dense = densify_path(robot, NEAR)
    for i, start in enumerate(starts):
        waypoints = np.concatenate([start[None], dense])
        theirs = simulate_rollouts(
            robot, config, near_room, waypoints, n_rollouts=1, rng=np.random.default_rng(0)
        )
        hits = theirs.collided[0, 1:]
        assert theirs.converged.all() and ours.converged[i]
        assert ours.collided[i] == hits.any()
        assert ours.first_collision[i] == (int(np.argmax(hits)) if hits.any() else -1)
    # the approach decides: these starts leave different play states, some touch
    assert 0 < ours.collided.sum() < 3


def test_rate_is_reproducible_and_does_not_depend_on_the_waypoints(robot, near_room):
    config = _uncertainty()
    first = simulate_motion(robot, NEAR, near_room, config, n_rollouts=30)
    assert len(np.unique(first.starts, axis=0)) == 30  # independent rollouts
    finer = np.linspace(*NEAR, 20)
    rates = [first.rate(), simulated_collision_rate(robot, finer, near_room, config, n_rollouts=30)]
    assert 0.1 < rates[0].p < 0.9  # near contact: the hysteresis decides
    assert rates[0].n + rates[0].n_unconverged == 30
    assert max(r.lower for r in rates) <= min(r.upper for r in rates)
    assert simulated_collision_rate(robot, NEAR, near_room, config, n_rollouts=30) == rates[0]
    other = simulate_motion(robot, NEAR[:1], near_room, config, n_rollouts=30, seed=1)
    assert not np.array_equal(other.starts, first.starts)


@pytest.mark.slow
def test_rate_with_200_rollouts_does_not_depend_on_the_waypoints(robot, near_room):
    rates = [
        simulated_collision_rate(robot, np.linspace(*NEAR, n), near_room, _uncertainty(), seed=3)
        for n in (2, 20, 40)
    ]
    assert 0.1 < rates[1].p < 0.9
    assert max(r.lower for r in rates) <= min(r.upper for r in rates)


@pytest.mark.parametrize("free_space", ["cavity", "soup"])
def test_body_collider_agrees_with_body_collisions(robot, free_space):
    rng = np.random.default_rng(0)
    commands = np.array([0.01, 0.01, 0.0, 0.0]) + rng.uniform(-0.008, 0.008, size=(120, 4))
    bodies = robot.body_vertices(robot.solve_displacements(commands, check_limits=False))
    bodies[0] = np.nan  # an unconverged shape: not colliding
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.035).apply_translation(BALL)
    env = _room(BALL, 0.035) if free_space == "cavity" else Environment(ball, free_space="soup")
    edges = body_edges(robot.body_faces())
    collider = BodyCollider(robot.body_faces(), bodies[1])
    for clearance in (0.0, 2e-3):
        expected = body_collisions(env, bodies, edges, clearance)
        assert 0.1 < expected.mean() < 0.9
        assert np.array_equal(collider.collides(env, bodies, clearance), expected)
    # along a motion, with what the earlier states taught it about the environment
    wide = np.array([[0.02, 0.0, 0.0, 0.0], [0.0, 0.02, 0.0, 0.0]])  # through the ball
    sweep = robot.body_vertices(robot.solve_displacements(densify_path(robot, wide, 4e-3)))
    memory = collider.memory(1)
    ours = [collider.collides(env, body[None], memory=memory)[0] for body in sweep]
    expected = body_collisions(env, sweep, edges)
    assert expected.any() and not expected.all()
    assert np.array_equal(ours, expected)
    # many bodies sharing one memory row in one call (the planner's validity checks)
    shared = collider.memory(1)
    for clearance in (0.0, 2e-3):
        for chunk in np.array_split(np.arange(len(bodies)), 3):
            got = collider.collides(
                env, bodies[chunk], clearance, memory=shared, rows=np.zeros(len(chunk), int)
            )
            assert np.array_equal(got, body_collisions(env, bodies[chunk], edges, clearance))
