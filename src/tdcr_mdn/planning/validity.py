"""The planner's validity rule on the robot itself: its body, its tendons and its data.

:class:`RobotValidity` is the :class:`~tdcr_mdn.planning.prm.ConfigurationValidity` the
PRM, the optimisers and the task generator use. A configuration (commanded tendon
displacements) is valid when

1. it lies in the **training support**, the region the captures cover
   (:class:`TrainingSupport`: within a radius of a configuration the models were trained
   on; elsewhere the learned models extrapolate);
2. the nominal rod solve converges **within the tension limit** (the data protocol drops
   configurations over it, so no model has seen them);
3. the **nominal body** mesh (commanded = effective displacements) keeps ``clearance``
   from the environment (every vertex free, no edge crossing the surface:
   :class:`~tdcr_mdn.planning.collider.BodyCollider`);
4. optionally, the paper's rule: every component mean of the predicted mixture is free
   with a clearance (:class:`~tdcr_mdn.planning.prm.MixtureValidity`).

A motion (a straight segment in displacement space) is valid when every state of
:func:`~tdcr_mdn.planning.rollouts.dense_motion` along it (the nominal body moves at most
``max_body_step`` between consecutive ones) is valid by rules 1-3, and by the mixture
rule's own motion test when it is on.

Start and goal need more: the robot rests there, and its shape varies with its history
(the hysteresis spread). :func:`endpoint_spread` measures that spread with the risk model
(the largest vertex displacement from the nominal body, a high quantile over the model's
realisations), and :meth:`RobotValidity.endpoints_valid` asks the nominal body's clearance
to exceed it (and ``endpoint_clearance``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from tdcr_mdn.planning.collider import BodyCollider
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.prm import MixtureValidity, interpolate_motion
from tdcr_mdn.planning.risk_validation import body_clearance
from tdcr_mdn.planning.rollouts import dense_motion
from tdcr_mdn.robot import TendonRobot

log = logging.getLogger(__name__)


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


class TrainingSupport:
    """The region of commanded displacements the training captures cover.

    A configuration is in the support when it lies within ``radius`` of one of the
    training configurations (a k-d tree query).

    Args:
        configurations: ``[N, T]`` m, the commanded displacements of the training captures.
        radius: m of displacement.
    """

    def __init__(self, configurations: Any, radius: float) -> None:
        d = np.unique(np.asarray(configurations, dtype=np.float64), axis=0)
        if d.ndim != 2 or len(d) < 2 or not np.isfinite(d).all():
            raise ValueError(
                f"training support: expected [N >= 2, T] finite configurations, got {d.shape}"
            )
        if not radius > 0:
            raise ValueError(f"training support: radius={radius!r} must be > 0 m")
        self.configurations = d
        self.radius = float(radius)
        self._tree = cKDTree(d)

    @classmethod
    def from_configurations(
        cls, configurations: Any, quantile: float = 0.95, scale: float = 1.0
    ) -> TrainingSupport:
        """The support whose radius is ``scale`` times the ``quantile`` of the training
        configurations' distances to their nearest other training configuration (how far
        apart the data lie)."""
        if not 0.0 < quantile <= 1.0 or not scale > 0:
            raise ValueError(f"support: quantile={quantile} in (0, 1], scale={scale} > 0")
        d = np.unique(np.asarray(configurations, dtype=np.float64), axis=0)
        if len(d) < 2:
            raise ValueError(f"training support: need >= 2 distinct configurations, got {len(d)}")
        gaps, _ = cKDTree(d).query(d, k=2)
        return cls(d, scale * float(np.quantile(gaps[:, 1], quantile)))

    def distance(self, configurations: Any) -> np.ndarray:
        """``[B, T]`` m -> ``[B]`` m, distance to the nearest training configuration."""
        d = np.atleast_2d(np.asarray(configurations, dtype=np.float64))
        if d.shape[1] != self.configurations.shape[1]:
            raise ValueError(
                f"configurations: expected [B, {self.configurations.shape[1]}], got {d.shape}"
            )
        return self._tree.query(d, k=1)[0]

    def contains(self, configurations: Any) -> np.ndarray:
        """``[B, T]`` m -> bool ``[B]``, within ``radius`` of a training configuration."""
        return self.distance(configurations) <= self.radius


def endpoint_spread(
    risk: Any, configurations: Any, n_samples: int = 500, quantile: float = 0.99, seed: int = 0
) -> np.ndarray:
    """``[B]`` m: how far the robot's body strays from its nominal shape at rest.

    For each configuration, the ``quantile`` over ``n_samples`` realisations of the risk
    model (:class:`~tdcr_mdn.planning.risk.RiskModel`: every member, a random history
    each) of the largest vertex displacement from the nominal body, to first order
    (``J delta``). NaN where the nominal solve does not converge.
    """
    d = np.atleast_2d(np.asarray(configurations, dtype=np.float64))
    body = risk.linearised_body(d)
    uniforms, normals, starts = risk.draws(n_samples, seed)
    spread = np.full(len(d), np.nan)
    for w in np.flatnonzero(body.converged):
        largest = []
        for member in risk.actuation.members:
            memory = risk.memory(d[w : w + 1], starts, member.memory_width)
            offsets = member.sample_offsets(d[w : w + 1], uniforms, normals, memory)[:, 0]
            moved = np.einsum("vkt,st->svk", body.jacobian[w], offsets)
            largest.append(np.linalg.norm(moved, axis=-1).max(axis=-1))
        spread[w] = float(np.quantile(np.concatenate(largest), quantile))
    return spread


@dataclass
class RobotValidity:
    """The planning rule on the robot (module docstring).

    Attributes:
        robot: the robot planned for (its nominal kinematics and tension limit).
        env: the environment (robot-base frame).
        clearance: m, the nominal body's least distance from the surface along motions.
        support: the training support (None: not checked).
        mixture: the paper's rule on the predicted mixture's means (None: not checked).
        max_body_step: m, the most the nominal body moves between checked states of a
            motion.
        risk: the risk model measuring the endpoints' spread (None: endpoints need only
            ``endpoint_clearance``).
        endpoint_clearance: m, the least nominal body clearance at a start or goal.
        spread_quantile: the quantile of :func:`endpoint_spread` at endpoints.
        coarse_step: m of displacement between the states a motion is first checked at
            (a quick rejection before the dense check).
    """

    robot: TendonRobot
    env: Environment
    clearance: float = 1e-3
    support: TrainingSupport | None = None
    mixture: MixtureValidity | None = None
    max_body_step: float = 1e-3
    risk: Any = None
    endpoint_clearance: float = 3e-3
    spread_quantile: float = 0.99
    coarse_step: float = 2e-3

    def __post_init__(self) -> None:
        for name in ("clearance", "endpoint_clearance"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"validity.{name}={getattr(self, name)!r}: must be >= 0 m")
        if not self.max_body_step > 0:
            raise ValueError(f"validity.max_body_step={self.max_body_step!r}: must be > 0 m")
        self._collider: BodyCollider | None = None
        self.n_states = 0  # configurations whose body was checked (states and motions)

    @classmethod
    def from_settings(
        cls, robot: TendonRobot, env: Environment, predict: Any, risk: Any, settings: Any
    ) -> RobotValidity:
        """The rule of a ``planner.validity`` block: the fields of this class (the nominal
        body's ``clearance``, ``endpoint_clearance``, ``spread_quantile``,
        ``max_body_step``, ``coarse_step``), the training support of the risk model's
        captures (``support_quantile``, ``support_scale``; none when the model records
        none) and the paper's rule on the mixture means of ``predict``
        (``mixture_clearance``, None: off; ``mixture_resolution``)."""
        s = dict(settings)
        mixture_clearance = s.pop("mixture_clearance", 0.010)
        resolution = s.pop("mixture_resolution", 1e-3)
        mixture = None
        if mixture_clearance is not None:
            mixture = MixtureValidity(predict, env, float(mixture_clearance), float(resolution))
        quantile, scale = s.pop("support_quantile", 0.95), s.pop("support_scale", 1.0)
        support = None
        if getattr(risk.actuation, "support", None) is not None:
            support = TrainingSupport.from_configurations(risk.actuation.support, quantile, scale)
        else:
            log.warning("risk model %s records no training support: not checked", risk.source)
        return cls(robot, env, support=support, mixture=mixture, risk=risk, **s)

    def _collides(self, vertices: np.ndarray, clearance: float) -> np.ndarray:
        if self._collider is None:
            finite = np.flatnonzero(np.isfinite(vertices).all(axis=(1, 2)))
            if finite.size == 0:
                return np.zeros(len(vertices), dtype=bool)
            self._collider = BodyCollider(self.robot.body_faces(), vertices[finite[0]])
            # the free balls found so far, one per body part, shared by every later check
            # (the planner's checks stay in one region: most parts are proven clear by them)
            self._memory = self._collider.memory(1)
        self.n_states += len(vertices)
        rows = np.zeros(len(vertices), dtype=np.int64)
        return self._collider.collides(
            self.env, vertices, clearance, memory=self._memory, rows=rows
        )

    def _in_support(self, d: np.ndarray) -> np.ndarray:
        return np.ones(len(d), dtype=bool) if self.support is None else self.support.contains(d)

    def states_valid(self, configurations: Any, clearance: float | None = None) -> np.ndarray:
        """``[B, T]`` m -> bool ``[B]`` (rules 1-4; the body keeps ``clearance``, default
        the rule's)."""
        d = np.atleast_2d(np.asarray(configurations, dtype=np.float64))
        ok = self._in_support(d)
        if self.mixture is not None and ok.any():
            ok[ok] = self.mixture.states_valid(d[ok])
        rows = np.flatnonzero(ok)
        if rows.size:
            sol = self.robot.solve_displacements(d[rows], check_limits=False)
            good = _numpy(sol.converged).astype(bool) & _numpy(sol.within_limits).astype(bool)
            vertices = np.asarray(self.robot.body_vertices(sol))
            margin = self.clearance if clearance is None else float(clearance)
            good[good] = ~self._collides(vertices[good], margin)
            ok[rows] = good
        return ok

    def motion_valid(self, start: Any, end: Any) -> bool:
        """The straight motion from ``start`` to ``end`` (``[T]`` m) is valid."""
        a, b = (np.asarray(x, dtype=np.float64) for x in (start, end))
        if self.support is not None:
            spacing = 0.5 * self.support.radius
            if not self.support.contains(interpolate_motion(a, b, spacing)).all():
                return False
        if self.mixture is not None and not self.mixture.motion_valid(a, b):
            return False
        # fail fast on states a coarse step apart, then check the dense motion through them
        coarse = interpolate_motion(a, b, self.coarse_step)
        if len(coarse) > 2 and not self.states_valid(coarse[1:-1]).all():
            return False
        motion = dense_motion(self.robot, coarse, self.max_body_step)
        if not (np.isfinite(motion.vertices).all() and motion.within_limits.all()):
            return False
        return not bool(self._collides(motion.vertices, self.clearance).any())

    def endpoints_valid(self, configurations: Any) -> np.ndarray:
        """``[B, T]`` m -> bool ``[B]``: valid, and the nominal body's clearance exceeds
        ``endpoint_clearance`` and the hysteresis spread there (:func:`endpoint_spread`)."""
        d = np.atleast_2d(np.asarray(configurations, dtype=np.float64))
        ok = self.states_valid(d, clearance=max(self.clearance, self.endpoint_clearance))
        if self.risk is not None and ok.any():
            rows = np.flatnonzero(ok)
            spread = endpoint_spread(self.risk, d[rows], quantile=self.spread_quantile)
            for row, margin in zip(rows, spread, strict=True):
                ok[row] = bool(np.isfinite(margin)) and bool(
                    self.states_valid(d[row : row + 1], clearance=max(margin, 0.0))[0]
                )
        return ok

    def endpoint_margins(self, configurations: Any) -> tuple[np.ndarray, np.ndarray]:
        """``[B, T]`` m -> ``(clearance, spread)``, ``[B]`` m each: the nominal body's
        signed clearance (NaN: no converged solve within the tension limit) and the
        hysteresis spread (:func:`endpoint_spread`; NaN without a risk model)."""
        d = np.atleast_2d(np.asarray(configurations, dtype=np.float64))
        clearance = body_clearance(self.robot, self.env, d)
        spread = np.full(len(d), np.nan)
        if self.risk is not None:
            spread = endpoint_spread(self.risk, d, quantile=self.spread_quantile)
        return clearance, spread
