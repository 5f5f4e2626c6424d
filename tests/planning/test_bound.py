"""The point bound against closed forms, Monte Carlo and its own prefilter; its trajectory
forms; the plain and importance-sampling Monte Carlo estimators."""

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation
from scipy.special import ndtr, ndtri

from tdcr_mdn.bench.plan import synthetic_mixtures
from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.bound import (
    component_bounds,
    importance_point_probability,
    monte_carlo_point_hits,
    monte_carlo_point_probability,
    point_bound,
    trajectory_point_bound,
    trajectory_point_bound_sum,
)


def _mixture(weights, means, covariances) -> GaussianMixture:
    """float64 mixture of batch 1 from covariances (U = Cholesky(precision)^T)."""
    precision = np.linalg.inv(np.asarray(covariances, dtype=np.float64))
    factors = np.swapaxes(np.linalg.cholesky(precision), -1, -2)
    return GaussianMixture(
        weights=torch.tensor([weights], dtype=torch.float64),
        means=torch.tensor(np.asarray([means], dtype=np.float64)),
        precision_factors=torch.from_numpy(np.ascontiguousarray(factors[None])),
    )


def _random_covariance(rng, scale=(0.001, 0.02)) -> np.ndarray:
    r = Rotation.random(random_state=rng).as_matrix()
    return r @ np.diag(rng.uniform(*scale, 3) ** 2) @ r.T


def _square(normal, offset, side=20.0) -> trimesh.Trimesh:
    """Square of the given side in the plane normal . x = offset, centred on the normal."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    c = offset * n
    h = side / 2
    verts = [c + h * (sx * e1 + sy * e2) for sx, sy in [(-1, -1), (1, -1), (1, 1), (-1, 1)]]
    return trimesh.Trimesh(verts, [[0, 1, 2], [0, 2, 3]], process=False)


@pytest.mark.parametrize("seed", range(6))
def test_one_component_and_a_plane_give_the_exact_gaussian_tail(seed):
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    cov = _random_covariance(rng)
    mean = rng.normal(scale=0.01, size=3)
    sd = np.sqrt(normal @ cov @ normal)
    distance = rng.uniform(0.3, 4.0) * sd
    env = Environment(_square(normal, normal @ mean + distance), free_space="soup")
    bound = point_bound(_mixture([1.0], [mean], [cov]), env)
    assert bound.shape == (1,)
    np.testing.assert_allclose(bound[0], 1.0 - ndtr(distance / sd), rtol=0, atol=1e-6)


def test_box_cavity_bound_is_above_monte_carlo_and_close_to_it():
    env = Environment(trimesh.creation.box(extents=[0.1, 0.08, 0.12]), free_space="cavity")
    assert env.is_closed
    cov_a = np.diag([0.012, 0.004, 0.004]) ** 2  # near the +x wall
    cov_b = np.diag([0.006, 0.006, 0.006]) ** 2  # near a corner
    cov_c = np.diag([0.004, 0.01, 0.003]) ** 2  # central, small
    gmm = _mixture(
        [0.5, 0.3, 0.2],
        [[0.03, 0.0, 0.0], [0.04, 0.03, 0.05], [0.0, 0.0, 0.0]],
        [cov_a, cov_b, cov_c],
    )
    bound = point_bound(gmm, env)[0]
    mc, se = monte_carlo_point_probability(gmm, env, 40_000, seed=1)
    assert 0.02 < mc[0] < 0.5  # a non-trivial case
    assert bound >= mc[0] - 4 * se[0]
    assert bound <= 1.1 * mc[0]  # a union bound over a few faces stays tight


def test_prefilter_never_changes_the_bound(cavity_env):
    gmm = synthetic_mixtures(24, 5, seed=3)
    with_filter = point_bound(gmm, cavity_env)
    without = point_bound(gmm, cavity_env, prefilter=False)
    assert ((with_filter > 1e-9) & (with_filter < 1)).sum() >= 5  # non-trivial bounds
    np.testing.assert_allclose(with_filter, without, rtol=1e-12, atol=1e-15)
    # Random triangle soups around random mixtures (large and small spreads).
    rng = np.random.default_rng(7)
    for trial in range(4):
        soup = trimesh.Trimesh(
            rng.uniform(-0.1, 0.1, (900, 3)), np.arange(900).reshape(300, 3), process=False
        )
        env = Environment(soup, free_space="soup")
        k = 3
        means = rng.uniform(-0.05, 0.05, (k, 3))
        covs = [_random_covariance(rng, (0.001, 0.01 * (trial + 1))) for _ in range(k)]
        gmm = _mixture(rng.dirichlet(np.ones(k)).tolist(), means, covs)
        a = point_bound(gmm, env)
        b = point_bound(gmm, env, prefilter=False)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
        terms_a, _ = component_bounds(gmm, env)
        terms_b, _ = component_bounds(gmm, env, prefilter=False)
        np.testing.assert_allclose(terms_a, terms_b, rtol=1e-12, atol=1e-15)


def test_bound_covers_monte_carlo_in_the_cavity(cavity_env):
    gmm = synthetic_mixtures(12, 4, seed=11)
    bound = point_bound(gmm, cavity_env)
    mc, se = monte_carlo_point_probability(gmm, cavity_env, 4000, seed=2)
    assert (mc > 0).any()
    assert np.all(bound >= mc - 4 * se - 1e-12)


def test_trivial_components_count_fully():
    env = Environment(trimesh.creation.box(extents=[0.1, 0.1, 0.1]), free_space="cavity")
    cov = np.eye(3) * 0.002**2
    outside = _mixture([0.3, 0.7], [[0.2, 0.0, 0.0], [0.0, 0.0, 0.0]], [cov, cov])
    terms, _ = component_bounds(outside, env)
    assert np.isinf(terms[0, 0]) and terms[0, 1] < 1e-12
    np.testing.assert_allclose(point_bound(outside, env), 0.3, atol=1e-12)
    on_surface = _mixture([0.4, 0.6], [[0.05, 0.0, 0.0], [0.0, 0.0, 0.0]], [cov, cov])
    np.testing.assert_allclose(point_bound(on_surface, env), 0.4, atol=1e-12)
    # A zero-weight trivial component does not count (and gives no NaN).
    zero = _mixture([0.0, 1.0], [[0.2, 0.0, 0.0], [0.0, 0.0, 0.0]], [cov, cov])
    assert point_bound(zero, env)[0] < 1e-12


def test_trajectory_bound():
    np.testing.assert_allclose(trajectory_point_bound([0.1, 0.2]), 1 - 0.9 * 0.8)
    np.testing.assert_allclose(trajectory_point_bound([[0.0, 0.0], [1.0, 0.3]]), [0.0, 1.0])
    assert trajectory_point_bound(np.full(1000, 1e-12)) == pytest.approx(1e-9, rel=1e-6)
    with pytest.raises(ValueError, match="waypoint_bounds"):
        trajectory_point_bound([0.2, 1.5])


def test_trajectory_point_bound_sum_is_the_union_bound():
    np.testing.assert_allclose(trajectory_point_bound_sum([0.1, 0.2]), 0.3)
    np.testing.assert_allclose(trajectory_point_bound_sum([[0.0, 0.0], [0.7, 0.6]]), [0.0, 1.0])
    # The union bound is never below the paper's form, and both agree to first order.
    p = np.random.default_rng(0).uniform(0.0, 0.05, (50, 12))
    assert (trajectory_point_bound_sum(p) >= trajectory_point_bound(p)).all()
    small = np.full(1000, 1e-12)
    assert trajectory_point_bound_sum(small) == pytest.approx(trajectory_point_bound(small))
    with pytest.raises(ValueError, match="waypoint_bounds"):
        trajectory_point_bound_sum([0.2, -0.1])


def _plane_at(distance_sd: float, n_waypoints: int, sigma: float = 0.01):
    """``n_waypoints`` one-component mixtures ``distance_sd`` standard deviations below a
    large square in z = 0: the probability of crossing it is the exact Gaussian tail."""
    env = Environment(_square([0.0, 0.0, 1.0], 0.0, side=40.0), free_space="soup")
    means = np.zeros((n_waypoints, 1, 3))
    means[:, 0, 2] = -np.asarray(distance_sd) * sigma
    gmm = GaussianMixture(
        weights=torch.ones(n_waypoints, 1, dtype=torch.float64),
        means=torch.from_numpy(means),
        precision_factors=torch.eye(3, dtype=torch.float64).expand(n_waypoints, 1, 3, 3) / sigma,
    )
    return gmm, env


@pytest.mark.parametrize("p", [1e-2, 1e-4])
def test_importance_sampling_is_unbiased_and_its_errors_are_honest(p):
    # 40 independent estimates of a closed-form tail: their mean is the tail, their spread
    # what the standard errors say (the estimate's distribution is right-skewed at small
    # n, so single z-scores have a heavier left tail; the right one stays thin).
    gmm, env = _plane_at(-ndtri(p), 40)
    np.testing.assert_allclose(point_bound(gmm, env), p, rtol=1e-6)
    estimate, stderr = importance_point_probability(gmm, env, 2000, seed=0)
    assert abs(estimate.mean() / p - 1) < 3 * estimate.std() / p / np.sqrt(40)
    assert 0.7 < estimate.std() / np.median(stderr) < 1.4
    assert ((estimate - p) / stderr > 1.645).mean() <= 0.1
    # Far better than plain sampling at small p (~60 times less variance at 1e-4).
    plain_se = np.sqrt(p * (1 - p) / 2000)
    assert np.median(stderr) < (0.2 if p < 1e-3 else 0.8) * plain_se


def test_importance_sampling_agrees_with_plain_monte_carlo_in_a_box_cavity():
    # Two components near a wall and a corner of a closed box: p about 1e-2.
    env = Environment(trimesh.creation.box(extents=[0.1, 0.08, 0.12]), free_space="cavity")
    gmm = _mixture(
        [0.6, 0.4],
        [[0.025, 0.01, 0.0], [0.03, 0.025, 0.045]],
        [np.diag([0.012, 0.004, 0.004]) ** 2, np.diag([0.005, 0.005, 0.005]) ** 2],
    )
    plain, plain_se = monte_carlo_point_probability(gmm, env, 200_000, seed=1)
    assert 0.005 < plain[0] < 0.02
    estimate, stderr = importance_point_probability(gmm, env, 40_000, seed=2)
    assert abs(estimate[0] - plain[0]) < 4 * np.hypot(stderr[0], plain_se[0])
    assert np.hypot(stderr[0], plain_se[0]) < 0.06 * plain[0]  # the comparison has teeth
    assert point_bound(gmm, env)[0] >= estimate[0] - 4 * stderr[0]
    hits = monte_carlo_point_hits(gmm, env, 1000, seed=3)
    assert hits.dtype == np.int64 and 0 <= hits[0] <= 1000
    with pytest.raises(ValueError, match="scale"):
        importance_point_probability(gmm, env, 10, scale=1.0)
    with pytest.raises(ValueError, match="defensive"):
        importance_point_probability(gmm, env, 10, defensive=0.0)


def test_bad_mixture_input(cavity_env):
    with pytest.raises(TypeError, match="GaussianMixture"):
        point_bound(np.zeros((1, 3)), cavity_env)
    gmm = synthetic_mixtures(2, 2)

    class Fake:
        weights = gmm.weights
        means = gmm.means.clone()
        precision_factors = gmm.precision_factors

    Fake.means[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="means"):
        point_bound(Fake(), cavity_env)
