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
2. at every checked state the nominal body mesh, its Jacobian with respect to the
   effective displacements (forward differences: one batched solve per tendon) and its
   signed distance to the environment (positive in free space, with the direction of
   steepest increase) are computed once;
3. a sample is one coherent realisation along the whole motion: the same uniform number
   (which mixture component) and the same normal vector at every state, mapped through the
   local mixture, so a sample is a smoothly varying offset, not independent noise per state
   (the estimate does not grow with the number of states). With a motion memory, each
   sample also has an unknown history: a straight approach from a start drawn uniformly
   from the displacement box (as the data protocol approaches its targets), after which
   the memory follows the commanded motion (a play operator per tendon);
4. the sample collides when, at some state, some body vertex's linearised signed distance
   ``s + g . (J delta)`` falls below the clearance;
5. every member of the actuation ensemble (``ActuationEnsemble``: models the captures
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
        """Nominal body and its Jacobian at ``[W, T]`` commanded displacements (m)."""
        d = np.asarray(states, dtype=np.float64)
        w, t = d.shape
        steps = np.concatenate([np.zeros((1, t)), JACOBIAN_STEP * np.eye(t)])  # [1 + T, T]
        batch = (d[None, :, :] + steps[:, None, :]).reshape(-1, t)
        sol = self.robot.solve_displacements(batch, check_limits=False)
        vertices = np.asarray(self.robot.body_vertices(sol)).reshape(1 + t, w, -1, 3)
        ok = np.asarray(sol.converged.detach().cpu().numpy(), dtype=bool).reshape(1 + t, w)
        jacobian = (vertices[1:] - vertices[:1]) / JACOBIAN_STEP  # [T, W, V, 3]
        return LinearisedBody(d, vertices[0], np.moveaxis(jacobian, 0, -1), ok.all(axis=0))

    def margins(
        self, body: LinearisedBody, env: Environment, clearance: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(b [W, V], a [W, V, T])``: a vertex is within ``clearance`` of the environment
        (or not in free space) when ``b + a . delta < 0`` for the offset ``delta``."""
        points = body.vertices.reshape(-1, 3)
        distance = env.clearance(points)
        free = env.is_free(points, 0.0)
        signed = np.where(free, distance, -distance)
        away = points - env.closest_points(points)  # from the surface towards the point
        norm = np.linalg.norm(away, axis=1, keepdims=True)
        direction = np.divide(away, norm, out=np.zeros_like(away), where=norm > 0)
        direction *= np.where(free, 1.0, -1.0)[:, None]  # steepest increase of the signed distance
        shape = body.vertices.shape[:2]
        gradient = np.einsum("wvk,wvkt->wvt", direction.reshape(*shape, 3), body.jacobian)
        return signed.reshape(shape) - float(clearance), gradient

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
        b, a = self.margins(body, env, clearance)
        rng = np.random.default_rng(seed)
        n, t = int(n_samples), self.robot.n_tendons
        uniforms, normals = rng.random(n), rng.standard_normal((n, t))
        # the unknown history: a straight approach from a start uniform in the box
        lo, hi = (np.asarray(x, dtype=np.float64) for x in self.robot.displacement_limits)
        starts = rng.uniform(lo, hi, (n, t))
        counts = []
        for member in self.actuation.members:
            memory = self.memory(states, starts, member.memory_width)
            offsets = member.sample_offsets(states, uniforms, normals, memory)
            counts.append(int(colliding_samples(b, a, offsets).sum()))
        return RateEstimate.from_members(counts, n)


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
