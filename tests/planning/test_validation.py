"""Validation: the point bound tested against Monte Carlo (exact binomial and importance-sampling
tests), and the simulated robot driven along trajectories."""

import numpy as np
import pytest
import torch
import trimesh
from omegaconf import OmegaConf
from scipy.special import ndtri
from scipy.stats import binom, binomtest, poisson_binom

from tdcr_mdn.config import build
from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.bound import point_bound
from tdcr_mdn.planning.validation import (
    MonteCarloCheck,
    ValidationSettings,
    binomial_sum_sf,
    body_collisions,
    body_edges,
    monte_carlo_check,
    pool_checks,
    pooled_binomial_test,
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


def test_monte_carlo_check_passes_a_true_bound_and_flags_a_false_one(room):
    # Components 2 and 3 sd below the lid of the box (a plane): the bound is the exact
    # tail; the third is far from every wall (bound ~0, importance-sampled, no hit).
    gmm = _one_component([[0.0, 0.0, 0.38], [0.0, 0.0, 0.37], [0.0, 0.0, 0.1]], sigma=0.01)
    settings = ValidationSettings(mc_samples=20_000, importance_samples=4000)
    check = monte_carlo_check(gmm, room, settings, seed=0)
    assert not check.violations.any() and not check.importance_violations.any()
    assert (check.lower <= check.estimate).all() and (check.estimate <= check.upper).all()
    assert (check.lower <= check.bound).all()
    assert np.isnan(check.importance_estimate[:2]).all()  # bounds 0.023 and 0.0013: plain only
    assert check.importance_estimate[2] == 0.0
    record = check.to_dict()
    assert record["waypoints"] == 3 and record["importance_waypoints"] == 1
    assert record["waypoint_violations"] == 0 and not record["binomial"]["rejected"]
    assert record["binomial"]["p_value"] > 0.05 and record["interval_confidence"] == 0.9
    assert record["importance_estimate"][:2] == [None, None]
    false = monte_carlo_check(gmm, room, settings, seed=0, bound=np.zeros(3))
    assert false.violations.tolist() == [True, True, False]
    assert false.importance_violations.tolist() == [True, True, False]
    record = false.to_dict()
    assert record["binomial"]["rejected"] and record["importance"]["rejected"]
    assert record["binomial"]["p_value"] == 0.0 and record["waypoint_violations"] == 2
    with pytest.raises(ValueError, match=r"validation\.mc_alpha=0\.5: must be in \(0, 0\.5\)"):
        ValidationSettings(mc_alpha=0.5)
    with pytest.raises(ValueError, match="bound: expected shape"):
        monte_carlo_check(gmm, room, settings, bound=np.zeros(2))


def test_binomial_sum_tail_is_exact():
    # Against scipy's Poisson-binomial (every Bernoulli trial listed), for every k.
    n, p = np.array([3, 5, 2, 4, 6]), np.array([0.1, 0.3, 0.05, 0.0, 1.0])
    reference = poisson_binom(np.repeat(p, n))
    for k in range(n.sum() + 2):
        assert binomial_sum_sf(k, n, p) == pytest.approx(reference.sf(k - 1), abs=1e-12)
    # Equal probabilities merge into one binomial; large counts take the FFT path.
    big = np.full(4, 20_000)
    for k in (23_500, 24_000, 24_400):
        expected = binom.sf(k - 1, big.sum(), 0.3)
        assert binomial_sum_sf(k, big, np.full(4, 0.3)) == pytest.approx(expected, abs=1e-10)
    mixed = np.array([1e-3, 2e-2, 5e-4])
    reference = poisson_binom(np.repeat(mixed, 300))
    for k in (0, 1, 3, 8, 15):
        assert binomial_sum_sf(k, [300] * 3, mixed) == pytest.approx(
            reference.sf(k - 1), rel=1e-9, abs=1e-14
        )
    with pytest.raises(ValueError, match="p in"):
        binomial_sum_sf(1, [3], [1.5])


def test_a_waypoint_violates_exactly_when_the_one_sided_binomial_test_rejects():
    # Bounds from 0.3 to 1.2 times the estimate: p-values on both sides of 0.05 and of 0.025.
    rng = np.random.default_rng(3)
    hits = rng.integers(1, 40, 200)
    bound = hits / 2000 * rng.uniform(0.3, 1.2, 200)
    unsampled = np.full(200, np.nan)
    check = MonteCarloCheck(bound, hits, 2000, 0.05, unsampled, unsampled)
    p_values = np.array([binomtest(int(k), 2000, b, alternative="greater").pvalue
                         for k, b in zip(hits, bound, strict=True)])  # fmt: skip
    assert ((p_values > 0.025) & (p_values < 0.05)).sum() > 5
    assert check.violations.tolist() == (p_values < 0.05).tolist()
    assert not check.importance_violations.any()


def test_pooled_binomial_test_has_its_level_and_power():
    # Waypoint probabilities at their bounds: rejected in at most alpha of the draws;
    # three times the bounds: rejected almost always.
    rng = np.random.default_rng(0)
    bound = np.array([2e-3, 5e-3, 1e-2, 1e-3, 4e-3])
    n = 10_000
    level = np.mean([
        pooled_binomial_test(rng.binomial(n, bound), n, bound, 0.05)["rejected"]
        for _ in range(400)
    ])  # fmt: skip
    power = np.mean([
        pooled_binomial_test(rng.binomial(n, 3 * bound), n, bound, 0.05)["rejected"]
        for _ in range(100)
    ])  # fmt: skip
    assert level <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 400) and power == 1.0
    assert level > 0.01  # exact, not uselessly conservative


def _near_plane(n_waypoints: int, p: float) -> tuple[GaussianMixture, Environment]:
    """Waypoints whose single component crosses a large square with probability ``p``."""
    square = trimesh.Trimesh(
        [[-20.0, -20.0, 0.0], [20.0, -20.0, 0.0], [20.0, 20.0, 0.0], [-20.0, 20.0, 0.0]],
        [[0, 1, 2], [0, 2, 3]],
        process=False,
    )
    sigma = 0.01
    means = np.zeros((n_waypoints, 3))
    means[:, 2] = ndtri(p) * sigma * np.linspace(0.98, 1.02, n_waypoints)
    return _one_component(means, sigma), Environment(square, free_space="soup")


def test_importance_sampling_finds_a_bound_three_times_too_low_at_small_p():
    # p ~ 1e-4 at 4 waypoints, where plain sampling sees ~1 hit per waypoint; the point
    # bound of a plane is the exact tail, so it is a valid and tight bound.
    gmm, env = _near_plane(4, 1e-4)
    exact = point_bound(gmm, env)
    assert np.all((exact > 0.7e-4) & (exact < 1.4e-4))
    settings = ValidationSettings(mc_samples=10_000, importance_samples=10_000)
    detected = {"binomial": 0, "importance": 0}
    false_alarms = {"binomial": 0, "importance": 0, "waypoints": 0}
    for seed in range(20):
        low = monte_carlo_check(gmm, env, settings, seed=seed, bound=exact / 3).to_dict()
        valid = monte_carlo_check(gmm, env, settings, seed=seed, bound=exact).to_dict()
        for test in ("binomial", "importance"):
            detected[test] += low[test]["rejected"]
            false_alarms[test] += valid[test]["rejected"]
        false_alarms["waypoints"] += valid["importance_violations"]
    assert detected["importance"] >= 19  # the old 3-sigma flag: 0 of 20
    assert detected["binomial"] < detected["importance"]  # plain sampling lacks the power
    assert false_alarms["importance"] <= 3 and false_alarms["binomial"] <= 3  # alpha = 0.05
    assert false_alarms["waypoints"] <= 0.05 * 80 + 3 * np.sqrt(0.05 * 80)


def test_pooling_checks_adds_up_their_waypoints():
    gmm, env = _near_plane(3, 1e-3)
    settings = ValidationSettings(mc_samples=3000, importance_samples=3000, importance_below=2e-3)
    records = [monte_carlo_check(gmm, env, settings, seed=s).to_dict() for s in range(3)]
    pooled = pool_checks(records, 0.05)
    assert pooled["waypoints"] == 9 and pooled["importance_waypoints"] == 9
    assert pooled["binomial"]["hits"] == sum(r["binomial"]["hits"] for r in records)
    assert pooled["binomial"]["expected_hits"] == pytest.approx(
        3000 * 3 * point_bound(gmm, env).sum()
    )
    assert pooled["importance"]["estimate"] == pytest.approx(
        sum(r["importance"]["estimate"] for r in records)
    )
    assert pooled["importance"]["stderr"] == pytest.approx(
        np.sqrt(sum(r["importance"]["stderr"] ** 2 for r in records))
    )
