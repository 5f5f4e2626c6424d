"""A lazy PRM (Bohlin and Kavraki 2000) whose roadmap is shared by the tasks of a rule.

When a motion check costs a rod solve per millimetre of body movement (the robot's rule:
:class:`~tdcr_mdn.planning.validity.RobotValidity`, about 0.3 s a motion in the effusion
mesh), OMPL's PRM spends its budget checking edges no path will use: in 10 s it grew about
10 milestones in effusion and solved none of the study's tasks there. OMPL's LazyPRM is
not in its Python bindings (ompl 2.0), so this is the algorithm on numpy and scipy:

1. milestones are drawn uniformly in the displacement box from a fixed seed, in batches of
   ``batch`` candidates checked at once (``states_valid``: one batched rod solve), and
   kept when valid; the roadmap of level ``L`` is the first ``n_milestones * 2**L``
   milestones, each joined to its ``k`` nearest (scipy's ``cKDTree``), start and goal
   joined to theirs;
2. on a level's roadmap, the shortest path from start to goal over the edges not known
   to be invalid (scipy's Dijkstra, Euclidean lengths) is checked edge by edge
   (``motion_valid``); an invalid edge is marked and the search repeats; a path whose edges
   are all valid is the answer;
3. with no path left the roadmap goes up a level, until ``max_milestones``.

The answer is the shortest valid path of the first level that has one: a function of
the seed, the task and the rule, not of the time the checks took or of the tasks planned
before (edge verdicts are facts about the rule and are kept for later tasks; a later task
does not see milestones an earlier one drew, only a level it needs). ``time_limit``
guards against a rule that is much slower than expected; a run it stops says so
(``Timeout``).
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree


class LazyRoadmap:
    """Milestones and edge verdicts of one validity rule in one displacement box.

    Args:
        validity: ``states_valid`` and ``motion_valid`` (the planning rule).
        lower, upper: ``[T]`` m, the displacement box.
        seed: seeds the milestones.
        batch: candidates drawn and checked at once.
    """

    def __init__(
        self, validity: Any, lower: np.ndarray, upper: np.ndarray, seed: int, batch: int = 256
    ) -> None:
        self.validity = validity
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.rng = np.random.default_rng(int(seed))
        self.batch = int(batch)
        self.milestones = np.zeros((0, self.lower.size))
        self.verdicts: dict[tuple[bytes, bytes], bool] = {}  # motion -> valid
        self.motion_checks = 0

    def grow(self, n: int, deadline: float) -> bool:
        """Draw until at least ``n`` milestones (False: stopped at ``deadline``)."""
        while len(self.milestones) < n:
            if time.perf_counter() > deadline:
                return False
            candidates = self.rng.uniform(self.lower, self.upper, (self.batch, self.lower.size))
            ok = np.asarray(self.validity.states_valid(candidates), dtype=bool)
            self.milestones = np.concatenate([self.milestones, candidates[ok]])
        return True

    def valid(self, a: np.ndarray, b: np.ndarray) -> bool:
        """The motion ``a -> b`` is valid (checked once, in a canonical direction)."""
        key = tuple(sorted((a.tobytes(), b.tobytes())))
        if key not in self.verdicts:
            first, second = (a, b) if key[0] == a.tobytes() else (b, a)
            self.verdicts[key] = bool(self.validity.motion_valid(first, second))
            self.motion_checks += 1
        return self.verdicts[key]


def lazy_shortest_path(
    roadmap: LazyRoadmap,
    start: np.ndarray,
    goal: np.ndarray,
    *,
    n_milestones: int = 64,
    max_milestones: int | None = 1024,
    neighbors: int = 10,
    time_limit: float = 60.0,
) -> tuple[np.ndarray | None, str, dict[str, int]]:
    """``(waypoints [N, T] or None, status, sizes)``: the module docstring's search.

    ``status`` is ``"Exact solution"``, ``"No solution"`` (``max_milestones`` reached) or
    ``"Timeout"``; ``sizes`` the last roadmap's ``vertices`` and ``edges`` (start and goal
    included) and the ``motion_checks`` made (verdicts known before are not counted).
    """
    if int(n_milestones) < 1 or int(neighbors) < 1:
        raise ValueError(f"n_milestones={n_milestones}, neighbors={neighbors}: both must be >= 1")
    if max_milestones is not None and int(max_milestones) < int(n_milestones):
        raise ValueError(f"max_milestones={max_milestones}: must be >= n_milestones")
    deadline = time.perf_counter() + float(time_limit)
    checks = roadmap.motion_checks
    size, sizes = int(n_milestones), {"vertices": 2, "edges": 0}
    while True:
        if not roadmap.grow(size, deadline):
            return None, "Timeout", {**sizes, "motion_checks": roadmap.motion_checks - checks}
        points = np.concatenate([[start, goal], roadmap.milestones[:size]])
        edges = _knn_edges(points, neighbors)
        sizes = {"vertices": len(points), "edges": len(edges)}
        path, timed_out = _search(roadmap, points, edges, deadline)
        sizes["motion_checks"] = roadmap.motion_checks - checks
        if path is not None:
            return points[path], "Exact solution", sizes
        if timed_out:
            return None, "Timeout", sizes
        if max_milestones is not None and size >= int(max_milestones):
            return None, "No solution", sizes
        size = 2 * size if max_milestones is None else min(2 * size, int(max_milestones))


def _knn_edges(points: np.ndarray, k: int) -> np.ndarray:
    """``[E, 2]`` (i < j) the undirected edges joining every point to its ``k`` nearest."""
    k = min(int(k), len(points) - 1)
    _, nearest = cKDTree(points).query(points, k=k + 1)
    pairs = np.stack([np.repeat(np.arange(len(points)), k), nearest[:, 1:].reshape(-1)], 1)
    return np.unique(np.sort(pairs, axis=1), axis=0)


def _search(
    roadmap: LazyRoadmap, points: np.ndarray, edges: np.ndarray, deadline: float
) -> tuple[list[int] | None, bool]:
    """The shortest path 0 -> 1 of valid edges (indices into ``points``), or None; True
    when the deadline stopped the search."""
    alive = np.ones(len(edges), dtype=bool)
    length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    index = {(int(i), int(j)): e for e, (i, j) in enumerate(edges)}
    while True:
        graph = coo_matrix(
            (length[alive], (edges[alive, 0], edges[alive, 1])), shape=(len(points),) * 2
        ).tocsr()
        _, previous = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
        if previous[1] < 0:
            return None, False
        path = [1]
        while path[-1] != 0:
            path.append(int(previous[path[-1]]))
        path.reverse()
        for a, b in itertools.pairwise(path):
            if time.perf_counter() > deadline:
                return None, True
            if not roadmap.valid(points[a], points[b]):
                alive[index[(min(a, b), max(a, b))]] = False
                break
        else:
            return path, False
