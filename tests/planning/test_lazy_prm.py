"""The lazy PRM: the shortest valid path of its roadmap, whatever was planned before, with
few motion checks; against the same roadmap with every edge checked."""

import itertools
import time

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from tdcr_mdn.planning.lazy_prm import LazyRoadmap, _knn_edges, lazy_shortest_path
from tdcr_mdn.planning.prm import StateValidity, interpolate_path, plan_prm

LOWER, UPPER = np.zeros(2), np.ones(2)
START, GOAL = np.array([0.1, 0.5]), np.array([0.9, 0.5])


class _Counted(StateValidity):
    """A wall at 0.45 < x < 0.55 with a gap 0.85 < y < 0.95 (or none); counts motions."""

    def __init__(self, gap: bool = True) -> None:
        def states(d):
            in_wall = (d[:, 0] > 0.45) & (d[:, 0] < 0.55)
            in_gap = (d[:, 1] > 0.85) & (d[:, 1] < 0.95) if gap else np.zeros(len(d), bool)
            return ~in_wall | in_gap

        super().__init__(states, resolution=0.002)
        self.motions = 0

    def motion_valid(self, start, end) -> bool:
        self.motions += 1
        return super().motion_valid(start, end)


def _lazy(validity, start=START, goal=GOAL, **settings):
    """``plan_prm`` with the lazy PRM in the unit box."""
    return plan_prm(
        start, goal, lower=LOWER, upper=UPPER, validity=validity, planner="LazyPRM", **settings
    )


def _length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def test_the_answer_is_the_shortest_valid_path_of_the_roadmap() -> None:
    """Every edge of the same roadmap checked, Dijkstra on the valid ones: the same length,
    and the lazy search checked a small share of the edges."""
    validity = _Counted()
    roadmap = LazyRoadmap(validity, LOWER, UPPER, seed=3)
    path, status, sizes = lazy_shortest_path(
        roadmap, START, GOAL, n_milestones=200, max_milestones=200, neighbors=8
    )
    assert status == "Exact solution" and path is not None
    np.testing.assert_array_equal(path[[0, -1]], [START, GOAL])
    assert all(validity.motion_valid(a, b) for a, b in itertools.pairwise(path))
    points = np.concatenate([[START, GOAL], roadmap.milestones[:200]])
    edges = _knn_edges(points, 8)
    ok = np.array([validity.motion_valid(points[i], points[j]) for i, j in edges])
    length = np.linalg.norm(points[edges[ok, 0]] - points[edges[ok, 1]], axis=1)
    graph = coo_matrix((length, (edges[ok, 0], edges[ok, 1])), shape=(len(points),) * 2)
    best = dijkstra(graph.tocsr(), directed=False, indices=0)[1]
    assert _length(path) == pytest.approx(best, rel=1e-12)
    assert sizes["edges"] == len(edges) and sizes["motion_checks"] < 0.25 * len(edges)


def test_tasks_planned_before_change_nothing_and_the_seed_fixes_the_answer() -> None:
    other = (np.array([0.2, 0.1]), np.array([0.8, 0.2]))
    alone = _lazy(_Counted(), *other)
    shared = _Counted()
    first = _lazy(shared)
    after = _lazy(shared, *other)
    assert first.solved and alone.solved and after.solved
    np.testing.assert_array_equal(after.waypoints, alone.waypoints)
    checks = shared.motions  # the verdicts are kept: the same task again checks nothing
    repeat = _lazy(shared)
    assert shared.motions == checks
    np.testing.assert_array_equal(repeat.waypoints, first.waypoints)
    again = _lazy(_Counted())
    np.testing.assert_array_equal(again.waypoints, first.waypoints)
    other_seed = _lazy(_Counted(), seed=2)
    assert other_seed.solved and not np.array_equal(other_seed.waypoints, first.waypoints)


def test_no_path_grows_to_the_largest_roadmap_then_says_so() -> None:
    result = _lazy(
        _Counted(gap=False),
        n_milestones=32,
        max_milestones=128,
    )
    assert not result.solved and result.status == "No solution"
    assert result.roadmap_vertices == 128 + 2 and result.waypoints.shape == (0, 2)
    unbounded = _lazy(
        _Counted(gap=False),
        max_milestones=None,
        time_limit=0.5,
    )
    assert not unbounded.solved and unbounded.status == "Timeout"


def test_interpolation_keeps_the_vertices_and_spreads_by_length() -> None:
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    out = interpolate_path(path, 11)
    assert len(out) == 11
    assert all((out == p).all(axis=1).any() for p in path)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.4, atol=0.11)  # 4 m in 10 nearly equal steps
    assert _length(out) == pytest.approx(4.0)
    np.testing.assert_array_equal(interpolate_path(path, 2), path)
    result = _lazy(
        _Counted(),
        n_waypoints=25,
    )
    assert len(result.waypoints) >= 25 and _Counted().states_valid(result.waypoints).all()


def test_bad_settings_name_the_field() -> None:
    roadmap = LazyRoadmap(_Counted(), LOWER, UPPER, seed=1)
    with pytest.raises(ValueError, match=r"n_milestones=0, neighbors=3"):
        lazy_shortest_path(roadmap, START, GOAL, n_milestones=0, neighbors=3)
    with pytest.raises(ValueError, match=r"max_milestones=10: must be >= n_milestones"):
        lazy_shortest_path(roadmap, START, GOAL, n_milestones=64, max_milestones=10)


class _Slow(_Counted):
    """The same rule, a millisecond slower per motion: only the clock differs."""

    def motion_valid(self, start, end) -> bool:
        time.sleep(1e-3)
        return super().motion_valid(start, end)


def test_the_same_seed_builds_the_same_roadmap_and_path_whatever_the_clock() -> None:
    """Issue 13: a roadmap grown for a time limit (OMPL's PRM in a thread) had 210 vertices
    in one run and 278 in the next. The lazy PRM's roadmap is a function of the seed: two
    constructions, one slower and with another time limit (a cap only), are identical."""
    fast, slow = (
        LazyRoadmap(_Counted(), LOWER, UPPER, seed=5),
        LazyRoadmap(_Slow(), LOWER, UPPER, seed=5),
    )
    a = lazy_shortest_path(fast, START, GOAL, n_milestones=64, max_milestones=256, time_limit=60.0)
    b = lazy_shortest_path(slow, START, GOAL, n_milestones=64, max_milestones=256, time_limit=600.0)
    assert a[1] == b[1] == "Exact solution" and a[2] == b[2]  # vertices, edges, checks
    np.testing.assert_array_equal(fast.milestones, slow.milestones)
    np.testing.assert_array_equal(a[0], b[0])
    first, second = _lazy(_Counted(), seed=5), _lazy(_Slow(), seed=5, time_limit=600.0)
    assert first.roadmap_vertices == second.roadmap_vertices
    np.testing.assert_array_equal(first.waypoints, second.waypoints)  # the initial trajectory
