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
4. a sample's body at a state is the linearised body ``vertex + J delta`` (first-order
   kinematics: on near-contact motions in the collapse mesh, 0.05 mm from the exact rod
   solve for a 3 mm move). How it meets the surface depends on the environment's rule:

   * open surfaces (``soup``: the real meshes, whose thin walls and membranes end within
     the samples' spread): exactly as
     :func:`~tdcr_mdn.planning.validation.body_collisions` decides for a solved body, a
     vertex within the clearance or not free, or an edge touching the surface (closest
     points, free-side tests, ray casts). A tangent plane through the nominal's nearest
     point read bodies passing beside a wall's free edge as colliding (0.93-0.99 where the
     exact bodies of the same samples collide in 0.15-0.80 on collapse motions) and
     cannot see an edge piercing a membrane between two vertices;
   * closed surfaces (``cavity``, ``outside``: no free edges): each vertex's signed
     distance to first order, ``s + g . (J delta)`` with ``g`` its gradient at the nominal
     vertex (validated against the simulated robot: ECE 0.019 in the cavity and the
     obstacle), at a fraction of the exact test's cost;
5. only the part of the body that can collide is asked about (:meth:`RiskModel.near_body`,
   :func:`colliding_samples`; for closed surfaces the vertices alone, without the edges'
   half-lengths). The body is cut once into compact parts (radius about
   :data:`PART_RADIUS` on the first state's shape); at every state each part's centre
   (its vertices' mean) gets one distance query and one free-side test. The ball about a
   free centre with radius its distance holds no surface, so a vertex inside it is free,
   and distance is 1-Lipschitz, so the vertex's distance is at least
   ``lower = distance(centre) - |vertex - centre|``; a vertex with ``lower - move`` above
   the clearance and above half the longest any of its edges can get (1 um spare for
   open3d's float32) can neither come within the clearance nor end an edge that touches
   the surface under any sample, and is never asked about. Per sample the same bound
   (the vertex's own distance less its move) skips the vertices and edges that cannot
   collide; the estimate equals the one on every vertex and edge (tested);
6. every member of the actuation ensemble (``ActuationEnsemble``: models the captures
   cannot tell apart) estimates the rate on the same random numbers.

The estimate is a :class:`~tdcr_mdn.planning.stats.RateEstimate`: ``p`` the members' mean
rate, the members' rates in ``members``, and a 95 % interval from the lowest to the highest
Clopper-Pearson limit of the members and of the same samples under draws of the model's
error (:meth:`RiskModel.error_shifts`: how far the mean offsets are from the captures',
measured on configurations no member trained on). Without that term the interval would
hold the Monte Carlo error and the members' disagreement only; near contact a 0.1 mm
error of the mean offset moves the rate by more than either.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tdcr_mdn.models.actuation import ActuationEnsemble, ActuationMDN
from tdcr_mdn.models.actuation_kernels import play_memory
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.risk_kernels import edge_queries, largest_singular_values, vertex_queries
from tdcr_mdn.planning.rollouts import DenseMotion, dense_motion
from tdcr_mdn.planning.stats import RateEstimate
from tdcr_mdn.planning.validation import body_edges
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.tracking.registry import is_mlflow_uri, load_actuation

DEFAULT_PATH = Path("models") / "risk" / "actuation.pt"
"""Where ``make run`` writes the trained actuation model (relative to the project root)."""
ERROR_DRAWS = 39  # draws of the model's error in an interval (RiskModel.error_shifts)
# samples each draw is counted on: a quarter of the default 1000, so the interval costs
# about 4x the estimate, not 14x; their wider Clopper-Pearson limits only widen it
ERROR_SAMPLES = 250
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


@dataclass
class NearBody:
    """The body vertices and edges some sample may bring into contact, at ``P`` (state,
    vertex) pairs (:meth:`RiskModel.near_body`).

    Attributes:
        env: the environment; clearance: m, the margin the body keeps.
        state: ``[P]`` the checked state of each pair.
        position: ``[P, 3]`` m, the nominal vertex; jacobian: ``[P, 3, T]`` m per m.
        signed: ``[P]`` m, its signed distance to the environment (negative: not free).
        edges: ``[Q, 2]`` body edges between pairs (of one state each).
        length: ``[Q]`` m, the edges' nominal lengths.
        gradient: ``[P, T]`` under a closed rule (tangent-plane mode), the signed
            distance's gradient with respect to the offsets (``g . J``); None: exact mode.
    """

    env: Environment
    clearance: float
    state: np.ndarray
    position: np.ndarray
    jacobian: np.ndarray
    signed: np.ndarray
    edges: np.ndarray
    length: np.ndarray
    gradient: np.ndarray | None = None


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
        self.edges = body_edges(robot.body_faces())  # [E, 2], the body mesh's edges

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
    def linearised_body(
        self, states: np.ndarray, nominal: DenseMotion | None = None
    ) -> LinearisedBody:
        """Nominal body and its Jacobian at ``[W, T]`` commanded displacements (m): the
        nominal shapes solved (or taken from ``nominal``, the :func:`dense_motion` that
        gave ``states``), then one batched solve per tendon, ``JACOBIAN_STEP`` away and
        warm-started from them (a step of 1e-5 m takes a Newton step or two)."""
        d = np.asarray(states, dtype=np.float64)
        w, t = d.shape
        if nominal is None:
            solved = self.robot.solve_displacements(d, check_limits=False)
            base = np.asarray(self.robot.body_vertices(solved))  # [W, V, 3]
        elif nominal.states.shape != d.shape or not np.array_equal(nominal.states, d):
            raise ValueError(
                f"nominal: a dense motion of other states ({nominal.states.shape}) than "
                f"states {d.shape}"
            )
        else:
            solved, base = nominal.nominal, nominal.vertices
        shifted = (d[None, :, :] + JACOBIAN_STEP * np.eye(t)[:, None, :]).reshape(-1, t)
        init = solved[np.tile(np.arange(w), t)]  # [T * W], tendon by tendon
        sol = self.robot.solve_displacements(shifted, init=init, check_limits=False)
        moved = np.asarray(self.robot.body_vertices(sol)).reshape(t, w, *base.shape[1:])
        ok = np.asarray(solved.converged.detach().cpu().numpy(), dtype=bool)
        ok &= np.asarray(sol.converged.detach().cpu().numpy(), dtype=bool).reshape(t, w).all(0)
        jacobian = (moved - base[None]) / JACOBIAN_STEP  # [T, W, V, 3]
        return LinearisedBody(d, base, np.moveaxis(jacobian, 0, -1), ok)

    def near_body(
        self,
        body: LinearisedBody,
        env: Environment,
        clearance: float,
        reach: np.ndarray | None = None,
    ) -> NearBody:
        """The part of the body that offsets no larger than ``reach [W, T]`` m may bring
        into contact (module docstring, step 4); None: every vertex and edge (no pruning).

        A vertex is kept when it may come within the clearance of the environment, or
        leave free space, or come within ``h_e`` of it for an edge ``e`` it ends
        (:meth:`near_vertices`), where ``h_e = (length_e + move_a + move_b) / 2`` bounds half
        the edge's length under any such offset (``move``: the most each end can move);
        an edge is kept when one of its ends is, and both its ends join the vertices kept.
        An edge left out has both ends farther than ``h_e`` from the surface, so no point
        of it touches the surface; a vertex left out stays free and farther than the
        clearance.
        """
        if env.is_closed:
            return _plane_body(self, body, env, clearance, reach)
        w_count, v_count = body.vertices.shape[:2]
        edges = self.edges
        column = np.sqrt(np.einsum("wvkt,wvkt->wvt", body.jacobian, body.jacobian))
        if reach is None:
            near = np.ones((w_count, v_count), dtype=bool)
        else:
            segment = body.vertices[:, edges[:, 0]] - body.vertices[:, edges[:, 1]]
            move = np.einsum("wvt,wt->wv", column, reach)
            half = 0.5 * (
                np.sqrt(np.einsum("wek,wek->we", segment, segment))
                + move[:, edges[:, 0]]
                + move[:, edges[:, 1]]
            )  # [W, E]
            threshold = np.full((w_count, v_count), float(clearance))
            for end in (0, 1):
                np.maximum.at(threshold, (slice(None), edges[:, end]), half)
            near = self.near_vertices(body, env, threshold, reach)
        touching = near[:, edges[:, 0]] | near[:, edges[:, 1]]  # [W, E]
        kept = near.copy()
        e_w, e_i = np.nonzero(touching)
        kept[e_w, edges[e_i, 0]] = kept[e_w, edges[e_i, 1]] = True
        state, vertex = np.nonzero(kept)
        slot = np.full(kept.shape, -1, dtype=np.int64)
        slot[state, vertex] = np.arange(len(state))
        position = body.vertices[state, vertex]
        signed = _signed_distance(env, position)
        pairs = np.stack([slot[e_w, edges[e_i, 0]], slot[e_w, edges[e_i, 1]]], axis=1)
        return NearBody(
            env,
            float(clearance),
            state,
            position,
            body.jacobian[state, vertex],
            signed,
            pairs,
            np.linalg.norm(position[pairs[:, 0]] - position[pairs[:, 1]], axis=1),
        )

    def near_vertices(
        self, body: LinearisedBody, env: Environment, clearance: Any, reach: np.ndarray
    ) -> np.ndarray:
        """``[W, V]`` bool: False where vertex ``v`` at state ``w`` is proven to stay farther
        than ``clearance`` (m, a float or ``[W, V]``) from the environment, and free, for
        every offset ``delta`` with ``|delta_t| <= reach[w, t]``, to first order (by the
        part centres: module docstring).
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
        return ~(free[:, owner] & (lower - clearance - move > _SLACK))

    def memory(
        self, states: np.ndarray, starts: np.ndarray, width: float | None
    ) -> np.ndarray | None:
        """``[n, W, T]`` motion memory along ``states`` after straight approaches from
        ``starts [n, T]`` m, for a play of half-width ``width`` (None: no memory)."""
        if width is None:
            return None
        return play_memory(states, starts, width)

    # ------------------------------------------------------------------ the estimate
    def collision_probability(
        self,
        path: Any,
        env: Environment,
        clearance: float = 0.0,
        n_samples: int = 1000,
        seed: int = 0,
        max_body_step: float = 1e-3,
        model_error: bool = True,
    ) -> RateEstimate:
        """``P_robot`` of the commanded ``path [W, T]`` m (waypoints in order) in ``env``.

        Returns a RateEstimate: ``p``, its 95 % interval, ``n = n_samples`` (or 0 with
        ``n_unconverged = n_samples`` when the nominal rod cannot be solved somewhere
        along the motion: then the risk is unknown, never zero). With ``model_error`` (and
        a model that records it) the interval also holds the error of the model's mean
        offsets (:meth:`error_shifts`); ``p`` is the same either way.
        """
        waypoints = np.atleast_2d(np.asarray(path, dtype=np.float64))
        if waypoints.shape[1] != self.robot.n_tendons or not np.isfinite(waypoints).all():
            raise ValueError(
                f"path: expected finite displacements [W, T={self.robot.n_tendons}] m, "
                f"got shape {waypoints.shape}"
            )
        if not clearance >= 0 or int(n_samples) < 1:
            raise ValueError(f"clearance={clearance} (>= 0 m), n_samples={n_samples} (>= 1)")
        motion = dense_motion(self.robot, waypoints, max_body_step=max_body_step)
        states = motion.states
        body = self.linearised_body(states, motion)
        if not body.converged.all():
            return RateEstimate.from_counts(0, 0, n_unconverged=int(n_samples))
        offsets = self.sample_offsets(states, n_samples, seed)
        shifts = self.error_shifts(seed) if model_error else np.zeros((0, self.robot.n_tendons))
        reach = np.max([np.abs(o).max(axis=0) for o in offsets], axis=0)  # [W, T]
        near = self.near_body(body, env, clearance, reach + np.abs(shifts).max(0, initial=0.0))
        counts = [int(colliding_samples(near, o).sum()) for o in offsets]
        m = min(int(n_samples), ERROR_SAMPLES)  # each draw on the first m samples
        shifted = [
            int(colliding_samples(near, offsets[j % len(offsets)][:m] + b).sum())
            for j, b in enumerate(shifts)
        ]
        return RateEstimate.from_members(counts, int(n_samples), shifted=shifted, n_shifted=m)

    def error_shifts(self, seed: int) -> np.ndarray:
        """``[J, T]`` m: ``J = ERROR_DRAWS`` draws of the model's error (a shift of the mean
        offset, the same at every state of the motion: the error varies slowly with the
        configuration), from the covariance measured on held-out captures
        (``ActuationEnsemble.model_error``); none when the model does not record it.

        Draw ``j`` shifts the first ``ERROR_SAMPLES`` samples of member ``j mod M`` (the same
        samples for every draw: only the shift differs); the estimate's interval spans the
        lowest to the highest Clopper-Pearson limit over the members and the shifted
        estimates, and the highest of ``J`` draws exceeds a given quantile of the error's
        effect with probability ``J / (J + 1)``: 97.5 % either side for ``J = 39``."""
        error = self.actuation.model_error
        if error is None:
            return np.zeros((0, self.robot.n_tendons))
        values, vectors = np.linalg.eigh(error)
        factor = vectors * np.sqrt(np.clip(values, 0.0, None))
        rng = np.random.default_rng([int(seed), 29])  # apart from draws(): p is unchanged
        return rng.standard_normal((ERROR_DRAWS, len(values))) @ factor.T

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


def colliding_samples(near: NearBody, offsets: np.ndarray) -> np.ndarray:
    """``[S]`` bool: the linearised body of sample ``s`` (``vertex + J delta`` with
    ``delta = offsets[s, w]``) collides at some checked state, as
    :func:`~tdcr_mdn.planning.validation.body_collisions` decides it: a vertex within the
    clearance or not free, or an edge touching the surface.

    Only vertices and edges that can collide are asked about. Distance is 1-Lipschitz, so a
    vertex moved by ``m`` keeps a signed distance of at least ``signed - |m|`` (and stays
    free while that is positive); a vertex whose bound exceeds the clearance is free and
    clear, and an edge of length ``L`` touches the surface only where one of its ends is
    within ``L / 2`` of it (1 um spare for open3d's float32 either way). The states are
    taken in turn; ``|J delta| <= sigma |delta|`` (``sigma``: the Jacobian's largest singular
    value) gives each vertex and edge a size of offset below which no sample can bring it
    into contact, so with the samples sorted by ``|delta|`` only the pairs beyond it are
    formed, and of those only the ones whose exact move ``J delta`` still allows contact are
    asked about; a sample that collided is not asked again.

    Args:
        near: the near body (:meth:`RiskModel.near_body`).
        offsets: ``[S, W, T]`` m, the samples' offsets at every state.
    """
    if near.gradient is not None:
        return _plane_collisions(near, offsets)
    n = offsets.shape[0]
    collided = np.zeros(n, dtype=bool)
    cuts = np.searchsorted(near.state, np.arange(offsets.shape[1] + 1))
    edge_cuts = np.searchsorted(near.state[near.edges[:, 0]], np.arange(offsets.shape[1] + 1))
    # |J delta| <= gain |delta| (gain: J's largest singular value), so a vertex is clear for
    # every sample with |delta| <= its threshold, and an edge for every sample with |delta| <=
    # the smaller of its ends' thresholds (their moves and the edge's growth included)
    gain = largest_singular_values(near.jacobian)
    vertex_limit = (near.signed - near.clearance - _SLACK) / gain
    a_all, b_all = (np.ascontiguousarray(x, dtype=np.int64) for x in near.edges.T)
    g_a, g_b = gain[a_all], gain[b_all]
    edge_limit = np.minimum(
        (near.signed[a_all] - _SLACK - 0.5 * near.length) / (1.5 * g_a + 0.5 * g_b),
        (near.signed[b_all] - _SLACK - 0.5 * near.length) / (1.5 * g_b + 0.5 * g_a),
    )
    jacobian, signed, position = (
        np.ascontiguousarray(x, dtype=np.float64)
        for x in (near.jacobian, near.signed, near.position)
    )
    for w in np.flatnonzero(np.diff(cuts)):
        alive = np.flatnonzero(~collided)
        if not len(alive):
            break
        lo, hi = cuts[w], cuts[w + 1]
        delta = np.ascontiguousarray(offsets[alive, w], dtype=np.float64)  # [s, T]
        size = np.linalg.norm(delta, axis=1)
        order = np.argsort(size, kind="stable")
        hit = np.zeros(len(alive), dtype=bool)
        sorted_size = size[order]
        s_v, moved = vertex_queries(
            sorted_size, order, vertex_limit[lo:hi], lo, jacobian, signed, position, delta,
            near.clearance, _SLACK,
        )  # fmt: skip
        if len(s_v):
            hit[s_v[~near.env.is_free(moved, near.clearance)]] = True
        e_lo, e_hi = edge_cuts[w], edge_cuts[w + 1]
        s_e, end_a, end_b = edge_queries(
            sorted_size, order, edge_limit[e_lo:e_hi], a_all[e_lo:e_hi], b_all[e_lo:e_hi],
            jacobian, signed, position, delta, hit, _SLACK,
        )  # fmt: skip
        if len(s_e):
            hit[s_e[near.env.segments_cross(end_a, end_b)]] = True
        collided[alive[hit]] = True
    return collided


def _plane_body(
    risk: RiskModel,
    body: LinearisedBody,
    env: Environment,
    clearance: float,
    reach: np.ndarray | None,
) -> NearBody:
    """:meth:`RiskModel.near_body` under a closed rule: the vertices that may come within
    the clearance (:meth:`RiskModel.near_vertices`), with the tangent plane of the
    signed distance at their nominal position."""
    shape = body.vertices.shape[:2]
    near = np.ones(shape, dtype=bool)
    if reach is not None:
        near = risk.near_vertices(body, env, float(clearance), reach)
    state, vertex = np.nonzero(near)
    position, jacobian = body.vertices[state, vertex], body.jacobian[state, vertex]
    t = jacobian.shape[-1]
    if len(position):
        away = position - env.closest_points(position)  # from the surface to the vertex
        distance = np.linalg.norm(away, axis=1)
        free = (distance > 0) & env.inside(position)
        signed = np.where(free, distance, -distance)
        direction = np.divide(
            away, distance[:, None], out=np.zeros_like(away), where=distance[:, None] > 0
        )
        direction *= np.where(free, 1.0, -1.0)[:, None]  # steepest increase
        gradient = np.einsum("nk,nkt->nt", direction, jacobian)
    else:
        signed, gradient = np.zeros(0), np.zeros((0, t))
    no_edges = np.zeros((0, 2), dtype=np.int64)
    return NearBody(
        env, float(clearance), state, position, jacobian, signed, no_edges, np.zeros(0),
        gradient,
    )  # fmt: skip


def _plane_collisions(near: NearBody, offsets: np.ndarray) -> np.ndarray:
    """:func:`colliding_samples` in tangent-plane mode: sample ``s`` collides where
    ``signed - clearance + gradient . offsets[s, state] < 0`` for some near vertex
    (vertices whose margin exceeds the most any sample can drop it are skipped)."""
    b = near.signed - near.clearance
    reach = np.abs(offsets).max(axis=0)  # [W, T]: no sample moves a tendon farther
    worst = (np.abs(near.gradient) * reach[near.state]).sum(-1)
    rows = np.flatnonzero(b < worst)
    collided = np.zeros(offsets.shape[0], dtype=bool)
    for start in range(0, len(rows), 4096):  # bounded memory: S x 4096 at a time
        r = rows[start : start + 4096]
        change = np.einsum("spt,pt->sp", offsets[:, near.state[r]], near.gradient[r])
        collided |= (b[r][None, :] + change < 0).any(axis=1)
    return collided


def _signed_distance(env: Environment, points: np.ndarray) -> np.ndarray:
    """``[N]`` m: distance to the surface, negative where a point is not free."""
    if not len(points):
        return np.zeros(0)
    distance = env.clearance(points)
    return np.where(env.inside(points), distance, -distance)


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
