"""The robot's collision probability along a commanded motion, from a whole-shape model.

``P_robot(path) = P(some point of the robot's body comes within clearance of the
environment at some instant of the commanded motion)``, under the robot's kinematic
uncertainty. The paper's point bound cannot give it: a per-point mixture has no joint
shape. :class:`RiskModel` models the whole shape through the actuation: the learned
distribution of the effective tendon displacements given the commanded ones
(``tdcr_mdn.models.actuation.ActuationMDN``, trained on effective displacements fitted to
the captured clouds), pushed through the robot's Cosserat kinematics.

For a path the estimate is Monte Carlo over ``n_samples`` realisations of the actuation:

1. the motion is sampled densely (``densify_path``: the nominal body moves at most
   ``max_body_step`` between checked states, the waypoints included);
2. at every checked state the nominal body mesh and its Jacobian with respect to the
   effective displacements (forward differences: one batched solve per tendon,
   warm-started from the nominal shapes) are computed once;
3. a sample is one coherent realisation along the whole motion: the same uniform number
   (which mixture component) and the same normal vector at every state, mapped through the
   local mixture, so a sample is a smoothly varying offset, not independent noise per state
   (the estimate does not grow with the number of states). With a motion memory, each
   sample also has an unknown history: a straight approach from a start drawn uniformly
   from the displacement box (as the data protocol approaches its targets), after which
   the memory follows the commanded motion (a play operator per tendon). Every member's
   offsets are drawn first; ``reach [W, T]``, the largest ``|offset|`` of any sample of any
   member per state and tendon, bounds how far vertex ``v`` can move to first order:
   ``move = sum_t |J[v, :, t]| reach[t]``;
4. the vertices that may come within the clearance get their signed distance to the
   environment (positive in free space, with the direction of steepest increase: one
   closest-point query and one free-side test per vertex); the others are proven clear
   and never asked about. The proof: the body is cut once into compact parts (radius
   about :data:`PART_RADIUS` on the first state's shape); at every state each part's
   centre (its vertices' mean) gets one distance query and one free-side test. The ball
   about a free centre with radius its distance holds no surface, so a vertex inside it
   is free, and distance is 1-Lipschitz, so the vertex's distance is at least
   ``lower = distance(centre) - |vertex - centre|``; a vertex with
   ``lower - clearance - move`` above 1 um (spare for open3d's float32) can come within the
   clearance under no sample. Each is a vertex the test of step 5 would skip anyway, so
   the estimate equals the one on every vertex's margin (:meth:`RiskModel.margins`);
5. the sample collides when, at some state, some body vertex's linearised signed distance
   ``s + g . (J delta)`` falls below the clearance (vertices whose margin exceeds the
   largest drop any sample can make are skipped: :func:`colliding_samples`);
6. every member of the actuation ensemble (``ActuationEnsemble``: models the captures
   cannot tell apart) estimates the rate on the same random numbers.

The estimate is a :class:`~tdcr_mdn.planning.stats.RateEstimate`: ``p`` the members' mean
rate, the 95 % interval from the lowest to the highest of the members' Clopper-Pearson
limits (the model's own uncertainty and the Monte Carlo error), the members' rates in
``members``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tdcr_mdn.models.actuation import (
    ActuationEnsemble,
    ActuationMDN,
    advance_memory,
    motion_memory,
)
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.rollouts import densify_path
from tdcr_mdn.planning.stats import RateEstimate
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.tracking.registry import is_mlflow_uri, load_actuation

DEFAULT_PATH = Path("models") / "risk" / "actuation.pt"
"""Where ``make run`` writes the trained actuation model (relative to the project root)."""
JACOBIAN_STEP = 1e-5  # m of tendon displacement in the forward differences
PART_RADIUS = 2e-2  # m, the body parts' target radius (their centres bound vertex distances)
_SLACK = 1e-6  # m, spare over open3d's float32 distances before a vertex is called clear


@dataclass
class LinearisedBody:
    """The nominal body along ``W`` checked states and its first-order change.

    Attributes:
        states: ``[W, T]`` m, the commanded displacements checked.
        vertices: ``[W, V, 3]`` m, nominal body vertices (robot-base frame).
        jacobian: ``[W, V, 3, T]`` m per m, d(vertex) / d(effective displacement).
        converged: ``[W]`` bool, every solve of the state converged.
    """

    states: np.ndarray
    vertices: np.ndarray
    jacobian: np.ndarray
    converged: np.ndarray


class RiskModel:
    """The robot's collision probability along commanded motions (module docstring).

    Args:
        actuation: the trained offset distribution (one model or an ensemble).
        robot: the robot whose kinematics the samples go through (the robot the
            captures came from).
        source: where the model came from (for messages and reports).
    """

    def __init__(
        self, actuation: ActuationEnsemble | ActuationMDN, robot: TendonRobot, source: str = ""
    ) -> None:
        if isinstance(actuation, ActuationMDN):
            actuation = ActuationEnsemble([actuation])
        if actuation.n_tendons != robot.n_tendons:
            raise ValueError(
                f"risk model {source!r}: {actuation.n_tendons} tendons, the robot has "
                f"{robot.n_tendons}"
            )
        self.actuation = actuation
        self.robot = robot
        self.source = source

    @classmethod
    def load(
        cls,
        path_or_uri: str | os.PathLike[str] | None = None,
        *,
        robot: TendonRobot | None = None,
        tracking_uri: str | None = None,
    ) -> RiskModel:
        """The trained model of a file or an MLflow URI (``models:/tdcr-risk/1``).

        Args:
            path_or_uri: None: the one ``make run`` trained (:data:`DEFAULT_PATH`).
            robot: the robot (None: the robot recorded with the model).
            tracking_uri: the MLflow store of an MLflow URI (None: as MLflow is set up).
        """
        reference = DEFAULT_PATH if path_or_uri is None else path_or_uri
        if not is_mlflow_uri(reference) and not Path(reference).is_file():
            hint = " (run `make run` or `tdcr-train-risk` first)" if path_or_uri is None else ""
            raise FileNotFoundError(f"risk model {reference} does not exist{hint}")
        actuation = load_actuation(reference, tracking_uri=tracking_uri)  # an ensemble
        if robot is None:
            if actuation.robot_config is None:
                raise ValueError(f"risk model {reference}: records no robot; pass robot=")
            robot = TendonRobot.from_config(actuation.robot_config)
        return cls(actuation, robot, source=str(reference))

    # ------------------------------------------------------------------ the body
    def linearised_body(self, states: np.ndarray) -> LinearisedBody:
        """Nominal body and its Jacobian at ``[W, T]`` commanded displacements (m): the
        nominal shapes solved, then one batched solve per tendon, ``JACOBIAN_STEP`` away
        and warm-started from them (a step of 1e-5 m takes a Newton step or two)."""
        d = np.asarray(states, dtype=np.float64)
        w, t = d.shape
        nominal = self.robot.solve_displacements(d, check_limits=False)
        shifted = (d[None, :, :] + JACOBIAN_STEP * np.eye(t)[:, None, :]).reshape(-1, t)
        init = nominal[np.tile(np.arange(w), t)]  # [T * W], tendon by tendon
        sol = self.robot.solve_displacements(shifted, init=init, check_limits=False)
        base = np.asarray(self.robot.body_vertices(nominal))  # [W, V, 3]
        moved = np.asarray(self.robot.body_vertices(sol)).reshape(t, w, *base.shape[1:])
        ok = np.asarray(nominal.converged.detach().cpu().numpy(), dtype=bool)
        ok &= np.asarray(sol.converged.detach().cpu().numpy(), dtype=bool).reshape(t, w).all(0)
        jacobian = (moved - base[None]) / JACOBIAN_STEP  # [T, W, V, 3]
        return LinearisedBody(d, base, np.moveaxis(jacobian, 0, -1), ok)

    def margins(
        self, body: LinearisedBody, env: Environment, clearance: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(b [W, V], a [W, V, T])``: a vertex is within ``clearance`` of the environment
        (or not in free space) when ``b + a . delta < 0`` for the offset ``delta``."""
        w, v, _, t = body.jacobian.shape
        b, a = _exact_margins(
            env, body.vertices.reshape(-1, 3), body.jacobian.reshape(-1, 3, t), clearance
        )
        return b.reshape(w, v), a.reshape(w, v, t)

    def pruned_margins(
        self, body: LinearisedBody, env: Environment, clearance: float, reach: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`margins` where a vertex may come within ``clearance`` under offsets no
        larger than ``reach [W, T]`` m (:meth:`near_vertices`); ``b = inf``, ``a = 0``
        elsewhere, where :meth:`margins` gives ``b`` above the most ``a . delta`` can drop.
        """
        near = self.near_vertices(body, env, clearance, reach)
        b = np.full(near.shape, np.inf)
        a = np.zeros(body.jacobian.shape[:2] + body.jacobian.shape[3:])
        b[near], a[near] = _exact_margins(env, body.vertices[near], body.jacobian[near], clearance)
        return b, a

    def near_vertices(
        self, body: LinearisedBody, env: Environment, clearance: float, reach: np.ndarray
    ) -> np.ndarray:
        """``[W, V]`` bool: False where vertex ``v`` at state ``w`` is proven to stay farther
        than ``clearance`` from the environment, and free, for every offset ``delta`` with
        ``|delta_t| <= reach[w, t]``, to first order (by the part centres: module docstring).
        """
        vertices = body.vertices
        parts = _parts(vertices[0], PART_RADIUS)
        owner = np.empty(vertices.shape[1], dtype=np.int64)
        for g, members in enumerate(parts):
            owner[members] = g
        centres = np.stack([vertices[:, members].mean(axis=1) for members in parts], axis=1)
        flat = centres.reshape(-1, 3)  # [W * G, 3]
        distance = env.clearance(flat).reshape(centres.shape[:2])
        free = env.inside(flat).reshape(centres.shape[:2])  # with distance > 0: is_free
        spread = vertices - centres[:, owner]  # [W, V, 3]
        lower = distance[:, owner] - np.sqrt(np.einsum("wvk,wvk->wv", spread, spread))
        column = np.sqrt(np.einsum("wvkt,wvkt->wvt", body.jacobian, body.jacobian))
        move = np.einsum("wvt,wt->wv", column, reach)  # the most J delta moves the vertex
        return ~(free[:, owner] & (lower - float(clearance) - move > _SLACK))

    def memory(
        self, states: np.ndarray, starts: np.ndarray, width: float | None
    ) -> np.ndarray | None:
        """``[n, W, T]`` motion memory along ``states`` after straight approaches from
        ``starts [n, T]`` m, for a play of half-width ``width`` (None: no memory)."""
        if width is None:
            return None
        n = len(starts)
        out = np.empty((n, *states.shape))
        out[:, 0] = motion_memory(states[0], starts, width)
        for w in range(1, len(states)):
            out[:, w] = advance_memory(out[:, w - 1], states[w - 1], states[w], width)
        return out

    # ------------------------------------------------------------------ the estimate
    def collision_probability(
        self,
        path: Any,
        env: Environment,
        clearance: float = 0.0,
        n_samples: int = 1000,
        seed: int = 0,
        max_body_step: float = 1e-3,
    ) -> RateEstimate:
        """``P_robot`` of the commanded ``path [W, T]`` m (waypoints in order) in ``env``.

        Returns a RateEstimate: ``p``, its 95 % interval, ``n = n_samples`` (or 0 with
        ``n_unconverged = n_samples`` when the nominal rod cannot be solved somewhere
        along the motion: then the risk is unknown, never zero).
        """
        waypoints = np.atleast_2d(np.asarray(path, dtype=np.float64))
        if waypoints.shape[1] != self.robot.n_tendons or not np.isfinite(waypoints).all():
            raise ValueError(
                f"path: expected finite displacements [W, T={self.robot.n_tendons}] m, "
                f"got shape {waypoints.shape}"
            )
        if not clearance >= 0 or int(n_samples) < 1:
            raise ValueError(f"clearance={clearance} (>= 0 m), n_samples={n_samples} (>= 1)")
        states = densify_path(self.robot, waypoints, max_body_step=max_body_step)
        body = self.linearised_body(states)
        if not body.converged.all():
            return RateEstimate.from_counts(0, 0, n_unconverged=int(n_samples))
        offsets = self.sample_offsets(states, n_samples, seed)
        reach = np.max([np.abs(o).max(axis=0) for o in offsets], axis=0)  # [W, T]
        b, a = self.pruned_margins(body, env, clearance, reach)
        counts = [int(colliding_samples(b, a, o).sum()) for o in offsets]
        return RateEstimate.from_members(counts, int(n_samples))

    def draws(self, n_samples: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The random numbers of ``n_samples`` realisations, in this order from ``seed``:
        the uniforms ``[S]`` (which component), the normals ``[S, T]``, then the approach
        starts ``[S, T]`` m (the unknown history: a straight approach from a start uniform
        in the displacement box). Everything that must see the same realisations as
        :meth:`collision_probability` draws them here."""
        rng = np.random.default_rng(seed)
        n, t = int(n_samples), self.robot.n_tendons
        uniforms, normals = rng.random(n), rng.standard_normal((n, t))
        lo, hi = (np.asarray(x, dtype=np.float64) for x in self.robot.displacement_limits)
        return uniforms, normals, rng.uniform(lo, hi, (n, t))

    def sample_offsets(self, states: np.ndarray, n_samples: int, seed: int) -> list[np.ndarray]:
        """Every member's ``[S, W, T]`` m offsets along ``states [W, T]``, all on the same
        random numbers of ``seed`` (:meth:`draws`)."""
        uniforms, normals, starts = self.draws(n_samples, seed)
        out = []
        for member in self.actuation.members:
            memory = self.memory(states, starts, member.memory_width)
            out.append(member.sample_offsets(states, uniforms, normals, memory))
        return out


def colliding_samples(b: np.ndarray, a: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``[S]`` bool: sample ``s`` has ``b[w, v] + a[w, v] . offsets[s, w] < 0`` somewhere.

    Args:
        b: ``[W, V]`` margins at the nominal body (negative: already colliding).
        a: ``[W, V, T]`` their gradients with respect to the offsets.
        offsets: ``[S, W, T]`` m, the samples' offsets at every state.

    Vertices whose margin exceeds the largest change any sample can make are skipped.
    """
    reach = np.abs(offsets).max(axis=0)  # [W, T]: no sample moves a tendon farther
    worst = (np.abs(a) * reach[:, None, :]).sum(-1)  # [W, V]: the most a margin can drop
    w_idx, v_idx = np.nonzero(b < worst)
    collided = np.zeros(offsets.shape[0], dtype=bool)
    for start in range(0, len(w_idx), 4096):  # bounded memory: S x 4096 at a time
        w, v = w_idx[start : start + 4096], v_idx[start : start + 4096]
        change = np.einsum("swt,wt->sw", offsets[:, w], a[w, v])  # [S, n]
        collided |= (b[w, v][None, :] + change < 0).any(axis=1)
    return collided


def _exact_margins(
    env: Environment, points: np.ndarray, jacobian: np.ndarray, clearance: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(b [N], a [N, T])`` of vertices ``points [N, 3]`` m with Jacobians ``[N, 3, T]``:
    the signed distance less ``clearance`` and its gradient with respect to the offsets
    (one closest-point query: the distance is the length to the closest point)."""
    if not len(points):
        return np.zeros(0), np.zeros((0, jacobian.shape[-1]))
    away = points - env.closest_points(points)  # from the surface towards the point
    distance = np.linalg.norm(away, axis=1)
    free = (distance > 0) & env.inside(points)  # env.is_free(points, 0.0)
    signed = np.where(free, distance, -distance)
    direction = np.divide(
        away, distance[:, None], out=np.zeros_like(away), where=distance[:, None] > 0
    )
    direction *= np.where(free, 1.0, -1.0)[:, None]  # steepest increase of the signed distance
    return signed - float(clearance), np.einsum("nk,nkt->nt", direction, jacobian)


def _parts(reference: np.ndarray, radius: float) -> list[np.ndarray]:
    """Vertex indices of compact parts of a shape ``[V, 3]``: split at the median of the
    widest axis until every part lies within ``radius`` of its mean (or has <= 4 vertices)."""
    todo, parts = [np.arange(len(reference))], []
    while todo:
        index = todo.pop()
        pts = reference[index]
        if len(index) <= 4 or np.linalg.norm(pts - pts.mean(axis=0), axis=1).max() <= radius:
            parts.append(index)
            continue
        order = index[np.argsort(pts[:, int(np.argmax(np.ptp(pts, axis=0)))], kind="stable")]
        todo += [order[: len(index) // 2], order[len(index) // 2 :]]
    return parts
