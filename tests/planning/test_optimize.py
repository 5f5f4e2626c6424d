"""Bayesian optimisation of a trajectory on a planted problem, and its random baseline."""

import itertools

import numpy as np
import pytest

from tdcr_mdn.planning.optimize import optimize_trajectory
from tdcr_mdn.planning.prm import StateValidity

LOWER, UPPER = np.zeros(2), np.ones(2)
CENTRE = np.array([0.5, 0.5])


def _planted_bound(d):
    """High (point) bound around the centre of the square, decaying away from it."""
    d = np.atleast_2d(d)
    return 0.2 * np.exp(-np.sum((d - CENTRE) ** 2, axis=1) / (2 * 0.15**2))


def _no_go_disc(d):
    """Valid outside a small disc at (0.5, 0.8): the trajectory must stay valid."""
    return np.linalg.norm(np.atleast_2d(d) - [0.5, 0.8], axis=1) > 0.05


VALIDITY = StateValidity(_no_go_disc, resolution=0.01)
STRAIGHT = np.linspace([0.1, 0.5], [0.9, 0.5], 7)


def _run(method, seed, n_iterations=12):
    return optimize_trajectory(
        STRAIGHT,
        objective=_planted_bound,
        validity=VALIDITY,
        lower=LOWER,
        upper=UPPER,
        n_iterations=n_iterations,
        n_candidates=64,
        radius=0.1,
        method=method,
        seed=seed,
    )


def test_bo_lowers_the_bound_never_gets_worse_and_stays_valid():
    result = _run("bo", seed=0)
    assert result.final < 0.8 * result.initial
    assert np.all(np.diff(result.history) <= 0)
    assert result.accepted.any()
    np.testing.assert_allclose(result.waypoints[[0, -1]], STRAIGHT[[0, -1]])
    np.testing.assert_allclose(result.waypoint_bounds, _planted_bound(result.waypoints))
    assert VALIDITY.states_valid(result.waypoints).all()
    path = result.waypoints
    assert all(VALIDITY.motion_valid(a, b) for a, b in itertools.pairwise(path))


def test_seeds_reproduce_and_baseline_uses_the_same_evaluation_count():
    a, b = _run("bo", seed=3, n_iterations=6), _run("bo", seed=3, n_iterations=6)
    np.testing.assert_array_equal(a.history, b.history)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    baseline = _run("random", seed=3, n_iterations=6)
    assert baseline.n_evaluations == a.n_evaluations == 6
    assert np.all(np.diff(baseline.history) <= 0)
    again = _run("random", seed=3, n_iterations=6)
    np.testing.assert_array_equal(baseline.history, again.history)


def test_bad_arguments():
    with pytest.raises(ValueError, match="method"):
        optimize_trajectory(
            STRAIGHT,
            objective=_planted_bound,
            validity=VALIDITY,
            lower=LOWER,
            upper=UPPER,
            method="grid",
        )
    with pytest.raises(ValueError, match="N >= 3"):
        optimize_trajectory(
            STRAIGHT[:2], objective=_planted_bound, validity=VALIDITY, lower=LOWER, upper=UPPER
        )
