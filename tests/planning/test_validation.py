"""Validation: the bound against Monte Carlo, and the simulated robot driven along trajectories."""

import numpy as np
import pytest
import torch
import trimesh
from omegaconf import OmegaConf

from tdcr_mdn.config import build
from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.validation import (
    body_collisions,
    body_edges,
    monte_carlo_check,
    simulate_rollouts,
)
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tests.helpers.configs import compose_config
from tests.helpers.paths import CONF_DIR as CONF

# Pulling tendon 0 bends the robot towards +x: with 20 mm the tip is near (0.13, 0, 0.11).
OBSTACLE = np.array([0.13, 0.0, 0.11])
TOWARDS_OBSTACLE = np.array([[0.0, 0, 0, 0], [0.01, 0, 0, 0], [0.02, 0, 0, 0]])
AWAY = np.array([[0.0, 0, 0, 0], [0.0, 0.01, 0.01, 0], [0.0, 0.02, 0.02, 0]])  # towards -x


def _uncertainty(name: str) -> HysteresisConfig:
    cfg = compose_config("plan", f"uncertainty={name}")
    return build(HysteresisConfig, cfg.uncertainty, field="uncertainty")


@pytest.fixture(scope="module")
def robot() -> TendonRobot:
    return TendonRobot.from_config(OmegaConf.load(CONF / "robot" / "tdcr_4tendon.yaml"))


@pytest.fixture(scope="module")
def room() -> Environment:
    """A closed box around the robot with one sphere obstacle where the +x bend ends."""
    box = trimesh.creation.box(extents=[0.6, 0.6, 0.6])
    box.apply_translation([0.0, 0.0, 0.1])
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    ball.apply_translation(OBSTACLE)
    return Environment(trimesh.util.concatenate([box, ball]), free_space="cavity")


def test_rollouts_through_an_obstacle_collide_and_far_from_it_do_not(robot, room):
    hysteresis = _uncertainty("hysteresis")
    into = simulate_rollouts(
        robot, hysteresis, room, TOWARDS_OBSTACLE, n_rollouts=4, rng=np.random.default_rng(0)
    )
    assert into.collided.shape == (4, 3) and into.converged.all()
    assert into.collided[:, -1].all() and not into.collided[:, 0].any()
    assert into.collision_rate == 1.0 and into.interior_collision_rate == 0.0
    # The hysteresis state is random per rollout: the effective displacements differ.
    assert np.ptp(into.effective[:, -1], axis=0).max() > 1e-5
    away = simulate_rollouts(
        robot, hysteresis, room, AWAY, n_rollouts=4, rng=np.random.default_rng(0)
    )
    assert not away.collided.any() and away.collision_rate == 0.0
    assert away.summary()["unconverged"] == 0
    assert np.all(away.tip_positions[:, -1, 0] < -0.1)  # bent away from the obstacle


def test_rollouts_without_uncertainty_follow_the_commands(robot, room):
    result = simulate_rollouts(
        robot, _uncertainty("none"), room, AWAY, n_rollouts=2, rng=np.random.default_rng(1)
    )
    np.testing.assert_allclose(result.effective, np.broadcast_to(AWAY, (2, 3, 4)))
    with pytest.raises(ValueError, match="n_rollouts"):
        simulate_rollouts(
            robot, _uncertainty("none"), room, AWAY, n_rollouts=0, rng=np.random.default_rng(1)
        )
    with pytest.raises(ValueError, match="waypoints"):
        simulate_rollouts(
            robot,
            _uncertainty("none"),
            room,
            AWAY[:, :3],
            n_rollouts=1,
            rng=np.random.default_rng(),
        )


def test_body_collision_rules(room):
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    assert body_edges(tri).tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [2, 3]]
    square = np.array(
        [[-0.01, -0.01, 0.0], [0.01, -0.01, 0.0], [0.01, 0.01, 0.0], [-0.01, 0.01, 0.0]]
    )
    edges = body_edges(tri)
    free = square + np.array([0.0, 0.0, 0.1])
    through = square * np.array([8.0, 1.0, 1.0]) + OBSTACLE  # an edge passes through the sphere
    outside = square + np.array([0.0, 0.0, 0.5])  # beyond the box: every vertex outside the cavity
    unsolved = np.full_like(square, np.nan)
    hit = body_collisions(room, np.stack([free, through, outside, unsolved]), edges)
    assert hit.tolist() == [False, True, True, False]
    near_wall = square + np.array([0.0, 0.0, 0.39])  # 1 cm below the lid
    assert not body_collisions(room, near_wall[None], edges)[0]
    assert body_collisions(room, near_wall[None], edges, clearance=0.02)[0]


def _one_component(mean, sigma: float) -> GaussianMixture:
    u = torch.eye(3, dtype=torch.float64)[None, None] / sigma
    return GaussianMixture(
        weights=torch.ones(len(mean), 1, dtype=torch.float64),
        means=torch.as_tensor(np.asarray(mean, dtype=np.float64))[:, None],
        precision_factors=u.expand(len(mean), 1, 3, 3),
    )


def test_monte_carlo_check_covers_the_estimate_and_flags_a_false_bound(room):
    # Components 2 and 3 sd from the lid of the box (a plane): the bound is the exact tail.
    gmm = _one_component([[0.0, 0.0, 0.38], [0.0, 0.0, 0.37], [0.0, 0.0, 0.1]], sigma=0.01)
    check = monte_carlo_check(gmm, room, n_samples=20_000, seed=0)
    assert not check.violations.any()
    assert (check.bound >= check.estimate - 3 * check.stderr).all()
    ratio = check.ratio
    assert np.isnan(ratio[2])  # nothing sampled hits: no ratio
    assert 0.8 < ratio[0] < 1.3 and 0.6 < ratio[1] < 1.6
    summary = check.summary()
    assert summary["waypoints"] == 3 and summary["waypoints_with_hits"] == 2
    assert summary["violations"] == 0 and summary["trajectory_ratio"] > 0.8
    false = monte_carlo_check(gmm, room, n_samples=20_000, seed=0, bound=np.zeros(3))
    assert false.violations.tolist() == [True, True, False]
    with pytest.raises(ValueError, match="mc_sigma"):
        monte_carlo_check(gmm, room, sigma=-1.0)
