"""Is the point bound true, and does the robot really collide less?

Two checks of a trajectory:

Monte Carlo (the point bound)
    At every waypoint, points are drawn from the predicted mixture and counted where they
    lie outside free space (the segment from the component mean crosses the mesh, or,
    under a closed rule, the point is not on the free side): the event the point bound
    bounds. Given the waypoints' point bounds ``p_t``, :func:`monte_carlo_check` tests,
    one-sided at level ``alpha`` (``validation.mc_alpha``), that every waypoint's
    probability is at most its bound:

    - per waypoint, exact: the bound is below the lower limit of the Clopper-Pearson
      interval of the hit count at confidence ``1 - 2 alpha``, i.e. the binomial test
      ``P(Binomial(n, p_t) >= hits_t) < alpha``;
    - pooled over the waypoints, exact: the total hit count against
      ``sum_t Binomial(n, p_t)`` (:func:`binomial_sum_sf`), the most the bounds allow
      (hit counts grow with the probabilities, so the test is conservative where the
      bounds are loose);
    - at the waypoints whose bound is below ``importance_below``, where plain sampling
      sees almost no hits, importance sampling
      (:func:`tdcr_mdn.planning.bound.importance_point_probability`) with a one-sided z
      test of the estimate against the bound, per waypoint and pooled (the sum of the
      estimates against the sum of the bounds). The z test is a normal approximation,
      sound here because every weight is at most ``1 / importance_defensive`` (measured
      at ``p = 1e-4`` with 10,000 points per waypoint and a tight bound: the pooled test
      of 4 waypoints rejects in 4.8 % of 1000 trials at ``alpha = 0.05``, the test of one
      waypoint in 2.8 %: the estimate is right-skewed, which errs on the safe side).

    Each per-waypoint test has level ``alpha``: among ``N`` waypoints whose bound is
    tight, about ``alpha N`` violations are expected by chance; a pooled test is one
    test. :func:`pool_checks` pools the checks of many trajectories.
The simulated robot
    :func:`simulate_rollouts` drives the path-dependent simulated robot along the
    commanded waypoints many times: each rollout starts with a random hysteresis state
    (``tdcr_mdn.sim.hysteresis``), follows the straight segments between waypoints, gets
    trial noise on every arrival, and the Cosserat rod is solved at the effective
    displacements. The robot's body mesh collides when a body vertex is not free or a
    body edge crosses the environment's surface (open3d ray casts,
    :meth:`Environment.is_free` and :meth:`Environment.segments_cross`).

:class:`ValidationSettings` is how a plan runs both checks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.signal import fftconvolve
from scipy.special import ndtr
from scipy.stats import binom

from tdcr_mdn.planning.bound import (
    check_environment,
    importance_point_probability,
    mixture_arrays,
    monte_carlo_point_hits,
    point_bound,
    trajectory_point_bound,
)
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.stats import clopper_pearson
from tdcr_mdn.sim.hysteresis import HysteresisConfig, TendonHysteresis, straight_path

TRAJECTORIES = ("initial", "bo", "random", "exhaustive")  # a plan's trajectories of each task


@dataclass
class ValidationSettings:
    """How a plan validates its trajectories (``validation:`` of ``conf/plan.yaml``;
    registered as the structured config ``schema/validation``).

    Attributes:
        mc_samples: plain Monte Carlo points per waypoint (exact binomial tests).
        mc_alpha: level of every one-sided test of the point bound, in (0, 0.5).
        importance_samples: importance-sampling points per waypoint whose point bound is
            below ``importance_below`` (0: no importance sampling).
        importance_below: point bounds below this get importance sampling.
        importance_scale: widening of the proposal, > 1.
        importance_defensive: share of the nominal component in the proposal, (0, 1].
        n_rollouts: simulated-robot rollouts per trajectory (0: no rollouts), along the
            whole motion (``tdcr_mdn.planning.simulated_collision_rate``).
        rollout_trajectories: which trajectories are rolled out.
        path_step: sampling of the commanded segments for the hysteresis, m.
        body_clearance: margin the body mesh keeps from the surface, m (the rollouts and
            ``P_robot``).
        risk_samples: realisations of the risk model per trajectory's ``P_robot``.
        max_body_step: m, the most the nominal body moves between checked states (the
            rollouts and ``P_robot``).
        seed: seeds the Monte Carlo samples and the rollouts (per task, see
            ``tdcr_mdn.planning.pipeline.run_task``).
    """

    mc_samples: int = 10_000
    mc_alpha: float = 0.05
    importance_samples: int = 10_000
    importance_below: float = 1e-3
    importance_scale: float = 2.5
    importance_defensive: float = 0.2
    n_rollouts: int = 50
    rollout_trajectories: tuple[str, ...] = ("initial", "bo")
    path_step: float = 1e-4
    body_clearance: float = 0.0
    risk_samples: int = 1000
    max_body_step: float = 1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        # OmegaConf's to_object passes lists for tuple fields
        if isinstance(self.rollout_trajectories, str):
            self.rollout_trajectories = (self.rollout_trajectories,)
        self.rollout_trajectories = tuple(str(v) for v in self.rollout_trajectories)
        for name, low, allowed in (
            ("mc_samples", 1, ">= 1"),
            ("importance_samples", 0, ">= 0"),
            ("n_rollouts", 0, ">= 0"),
            ("risk_samples", 1, ">= 1"),
            ("seed", None, "an integer"),
        ):
            value = getattr(self, name)
            is_int = isinstance(value, int | np.integer) and not isinstance(value, bool)
            if not is_int or (low is not None and value < low):
                raise ValueError(f"validation.{name}={value!r}: must be {allowed} (an integer)")
        for name, ok, allowed in (
            ("mc_alpha", lambda v: 0 < v < 0.5, "in (0, 0.5)"),
            ("importance_below", lambda v: 0 <= v <= 1, "in [0, 1]"),
            ("importance_scale", lambda v: np.isfinite(v) and v > 1, "> 1"),
            ("importance_defensive", lambda v: 0 < v <= 1, "in (0, 1]"),
            ("path_step", lambda v: np.isfinite(v) and v > 0, "> 0 (metres)"),
            ("body_clearance", lambda v: np.isfinite(v) and v >= 0, ">= 0 (metres)"),
            ("max_body_step", lambda v: np.isfinite(v) and v > 0, "> 0 (metres)"),
        ):
            value = getattr(self, name)
            number = isinstance(value, int | float | np.number) and not isinstance(value, bool)
            if not number or not ok(float(value)):
                raise ValueError(f"validation.{name}={value!r}: must be {allowed} (a number)")
        unknown = set(self.rollout_trajectories) - set(TRAJECTORIES)
        if unknown:
            raise ValueError(
                f"validation.rollout_trajectories: unknown {sorted(unknown)}; "
                f"allowed {list(TRAJECTORIES)}"
            )


# ---------------------------------------------------------------------- the tests
def binomial_sum_sf(k: int, n: Any, p: Any) -> float:
    """``P(K >= k)`` for ``K = sum_t Binomial(n_t, p_t)``, independent: exact.

    The distribution of the partial sums is convolved (direct or FFT by size; binomials
    with equal ``p`` merged first) on ``0 .. k - 1`` only, each binomial and the partial
    sums cut where their mass is below 1e-30 (each binomial to its mean +- 40 sd + 40),
    so the result is accurate to about 1e-12 absolute. Cost ``O(T w log w)`` for ``T``
    distinct probabilities and the partial sums' width ``w`` (at most ``k``).

    Args:
        k: the observed total.
        n: ``[T]`` trials of each binomial.
        p: ``[T]`` their probabilities, in [0, 1].
    """
    n = np.asarray(n, dtype=np.int64).reshape(-1)
    p = np.asarray(p, dtype=np.float64).reshape(-1)
    if n.shape != p.shape or (n < 0).any() or not ((p >= 0) & (p <= 1)).all():
        raise ValueError(f"n {n.shape}, p {p.shape}: need equal shapes, n >= 0, p in [0, 1]")
    k = int(k) - int(n[p >= 1].sum())  # certain events
    random = (p > 0) & (p < 1) & (n > 0)
    if k <= 0 or n[random].sum() < k:
        return 1.0 if k <= 0 else 0.0
    # Binomial(n1, p) + Binomial(n2, p) = Binomial(n1 + n2, p).
    probs, group = np.unique(p[random], return_inverse=True)
    trials = np.bincount(group, weights=n[random]).round().astype(np.int64)
    below, start = np.ones(1), 0  # P(partial sum = start + j), for start + j < k
    for n_t, p_t in zip(trials, probs, strict=True):
        mean, spread = n_t * p_t, 40.0 * np.sqrt(n_t * p_t * (1 - p_t)) + 40.0
        lo = int(max(0.0, np.floor(mean - spread)))
        hi = int(min(n_t, k - 1 - start, np.ceil(mean + spread)))
        if hi < lo:  # every partial sum reaches k (but for mass below the cut)
            return 1.0
        pmf = binom.pmf(np.arange(lo, hi + 1), n_t, p_t)
        kept = np.flatnonzero(pmf >= 1e-30 * pmf.max())
        pmf, lo = pmf[kept[0] : kept[-1] + 1], lo + int(kept[0])
        if pmf.size * below.size > 1_000_000:
            below = np.clip(fftconvolve(below, pmf), 0.0, None)
        else:
            below = np.convolve(below, pmf)
        start += lo
        below = below[: k - start]
        first = int(np.argmax(below >= 1e-30 * below.max()))  # drop negligible low sums
        below, start = below[first:], start + first
    return float(np.clip(1.0 - below.sum(), 0.0, 1.0))


def importance_p_values(estimate: Any, stderr: Any, bound: Any) -> np.ndarray:
    """One-sided z-test p-values of "the probability is at most ``bound``" from
    importance-sampling estimates: ``1 - Phi((estimate - bound) / stderr)``; with a zero
    standard error, 0 if the estimate exceeds the bound, else 1. ``[N]`` -> ``[N]``."""
    est, se, b = (np.asarray(x, dtype=np.float64) for x in (estimate, stderr, bound))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (est - b) / se
    return np.where(se > 0, ndtr(-z), np.where(est > b, 0.0, 1.0))


def pooled_binomial_test(hits: Any, n_samples: Any, bound: Any, alpha: float) -> dict[str, Any]:
    """The exact pooled test of plain Monte Carlo ``hits [N]`` of ``n_samples`` points
    (one number or ``[N]``) against the point bounds ``[N]``: :func:`binomial_sum_sf`.

    Returns:
        ``method``, ``waypoints``, ``hits`` (total), ``expected_hits`` (``sum n p``, the
        most the bounds allow on average), ``estimate`` and ``bound`` (sums of the
        waypoints' estimates and bounds), ``p_value`` (None: no waypoint), ``alpha`` and
        ``rejected`` (``p_value < alpha``).
    """
    k = np.asarray(hits, dtype=np.int64).reshape(-1)
    b = np.asarray(bound, dtype=np.float64).reshape(-1)
    n = np.broadcast_to(np.asarray(n_samples, dtype=np.int64), k.shape)
    p_value = binomial_sum_sf(int(k.sum()), n, b) if len(k) else None
    return {
        "method": "exact binomial",
        "waypoints": len(k),
        "hits": int(k.sum()),
        "expected_hits": float((n * b).sum()),
        "estimate": float((k / n).sum()),
        "bound": float(b.sum()),
        "p_value": p_value,
        "alpha": float(alpha),
        "rejected": p_value is not None and p_value < alpha,
    }


def pooled_importance_test(estimate: Any, stderr: Any, bound: Any, alpha: float) -> dict[str, Any]:
    """The pooled z test of importance-sampling estimates ``[N]`` (standard errors
    ``[N]``) against the point bounds ``[N]``: ``sum estimate`` against ``sum bound``.

    Returns:
        ``method``, ``waypoints``, ``estimate``, ``stderr``, ``bound`` (sums),
        ``p_value`` (None: no waypoint), ``alpha`` and ``rejected``.
    """
    est, se, b = (np.asarray(x, dtype=np.float64).reshape(-1) for x in (estimate, stderr, bound))
    total_se = float(np.sqrt((se**2).sum()))
    p_value = float(importance_p_values(est.sum(), total_se, b.sum())) if len(est) else None
    return {
        "method": "importance z",
        "waypoints": len(est),
        "estimate": float(est.sum()),
        "stderr": total_se,
        "bound": float(b.sum()),
        "p_value": p_value,
        "alpha": float(alpha),
        "rejected": p_value is not None and p_value < alpha,
    }


# ---------------------------------------------------------------------- the check
@dataclass
class MonteCarloCheck:
    """The point bound against Monte Carlo at ``N`` waypoints.

    Attributes:
        bound: ``[N]`` point bound of each waypoint's mixture.
        hits: ``[N]`` plain Monte Carlo points outside free space, of ``n_samples``.
        n_samples: plain points per waypoint.
        alpha: level of the one-sided tests.
        importance_estimate: ``[N]`` importance-sampling estimate (NaN: not sampled).
        importance_stderr: ``[N]`` its standard error (NaN: not sampled).
        importance_samples: importance-sampling points per sampled waypoint.
        lower, upper: ``[N]`` Clopper-Pearson interval of ``hits`` at ``1 - 2 alpha``.
    """

    bound: np.ndarray
    hits: np.ndarray
    n_samples: int
    alpha: float
    importance_estimate: np.ndarray
    importance_stderr: np.ndarray
    importance_samples: int = 0
    lower: np.ndarray = field(init=False)
    upper: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        confidence = 1.0 - 2.0 * self.alpha
        limits = [clopper_pearson(k, self.n_samples, confidence) for k in self.hits]
        self.lower, self.upper = np.asarray(limits, dtype=np.float64).reshape(-1, 2).T

    @property
    def estimate(self) -> np.ndarray:
        """``[N]`` plain estimate ``hits / n_samples``."""
        return self.hits / self.n_samples

    @property
    def violations(self) -> np.ndarray:
        """``[N]`` bool: the bound is below the interval's lower limit (exact, level alpha)."""
        return self.bound < self.lower

    @property
    def importance_violations(self) -> np.ndarray:
        """``[N]`` bool: importance sampling puts the probability above the bound (z test;
        False where not sampled)."""
        tested = np.isfinite(self.importance_estimate)
        p = importance_p_values(
            np.where(tested, self.importance_estimate, 0.0),
            np.where(tested, self.importance_stderr, 1.0),
            self.bound,
        )
        return tested & (p < self.alpha)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the per-waypoint arrays (None where not importance-sampled), the
        counts of per-waypoint violations and the pooled ``binomial`` and
        ``importance`` tests."""

        def listed(x: np.ndarray) -> list[float | None]:
            return [float(v) if np.isfinite(v) else None for v in x]

        out = {
            "bound": self.bound.tolist(),
            "hits": self.hits.tolist(),
            "estimate": self.estimate.tolist(),
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "violated": self.violations.tolist(),
            "importance_estimate": listed(self.importance_estimate),
            "importance_stderr": listed(self.importance_stderr),
            "importance_violated": self.importance_violations.tolist(),
            "n_samples": self.n_samples,
            "importance_samples": self.importance_samples,
            "interval_confidence": 1.0 - 2.0 * self.alpha,
            "trajectory_estimate": float(trajectory_point_bound(self.estimate)),
        }
        return {**out, **pool_checks([out], alpha=self.alpha)}


def pool_checks(checks: Sequence[Mapping[str, Any]], alpha: float) -> dict[str, Any]:
    """The tests over the waypoints of one or many checks (their per-waypoint arrays, as
    in :meth:`MonteCarloCheck.to_dict`; e.g. every trajectory of a plan, sampled
    independently): the number of waypoints, of per-waypoint violations (plain and
    importance), of importance-sampled waypoints, and the pooled ``binomial`` and
    ``importance`` tests at level ``alpha``."""

    def cat(key: str) -> np.ndarray:
        return np.asarray([v for c in checks for v in c[key]], dtype=np.float64)

    bound, hits = cat("bound"), cat("hits").astype(np.int64)
    n = np.asarray([c["n_samples"] for c in checks for _ in c["bound"]], dtype=np.int64)
    sampled = np.asarray(
        [v is not None for c in checks for v in c["importance_estimate"]], dtype=bool
    )
    is_est = np.asarray([v for c in checks for v in c["importance_estimate"] if v is not None])
    is_se = np.asarray([v for c in checks for v in c["importance_stderr"] if v is not None])
    return {
        "waypoints": len(bound),
        "alpha": float(alpha),
        "waypoint_violations": int(sum(sum(c["violated"]) for c in checks)),
        "importance_waypoints": int(sampled.sum()),
        "importance_violations": int(sum(sum(c["importance_violated"]) for c in checks)),
        "binomial": pooled_binomial_test(hits, n, bound, alpha),
        "importance": pooled_importance_test(is_est, is_se, bound[sampled], alpha),
    }


def _seed_child(seed: int | np.random.SeedSequence | None, i: int) -> np.random.SeedSequence:
    """The ``i``-th independent stream of ``seed`` (the same for the same seed)."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, i))


def monte_carlo_check(
    gmm: Any,
    env: Environment,
    settings: ValidationSettings | None = None,
    *,
    seed: int | np.random.SeedSequence | None = 0,
    bound: Any = None,
) -> MonteCarloCheck:
    """Test :func:`point_bound` against Monte Carlo at each of the mixture's ``B`` waypoints.

    Args:
        gmm: mixtures of batch ``B`` (one per waypoint), robot-base frame, metres.
        env: the environment.
        settings: the ``mc_*`` and ``importance_*`` fields of :class:`ValidationSettings`
            (default: its defaults).
        seed: seeds the samples (plain and importance sampling get independent streams).
        bound: ``[B]`` the point bounds if already computed.

    Cost: ``mc_samples`` ray casts per waypoint (4 per point under a closed rule, which
    also asks which side the point is on), plus ``importance_samples`` per waypoint
    whose bound is below ``importance_below``.
    """
    s = ValidationSettings() if settings is None else settings
    if not isinstance(s, ValidationSettings):
        raise TypeError(f"settings: expected ValidationSettings, got {type(s).__name__}")
    check_environment(env)
    w, mu, u = mixture_arrays(gmm)
    p = point_bound(gmm, env) if bound is None else np.asarray(bound, dtype=np.float64)
    if p.shape != (len(w),):
        raise ValueError(f"bound: expected shape ({len(w)},), got {p.shape}")
    if not (np.isfinite(p) & (p >= 0) & (p <= 1)).all():
        i = int(np.flatnonzero(~(np.isfinite(p) & (p >= 0) & (p <= 1)))[0])
        raise ValueError(f"bound[{i}]={p[i]!r}: point bounds must be probabilities in [0, 1]")
    hits = monte_carlo_point_hits(gmm, env, int(s.mc_samples), seed=_seed_child(seed, 0))
    estimate, stderr = np.full(len(w), np.nan), np.full(len(w), np.nan)
    rows = np.flatnonzero(p < s.importance_below) if s.importance_samples > 0 else []
    if len(rows):
        sub = SimpleNamespace(weights=w[rows], means=mu[rows], precision_factors=u[rows])
        estimate[rows], stderr[rows] = importance_point_probability(
            sub,
            env,
            int(s.importance_samples),
            scale=s.importance_scale,
            defensive=s.importance_defensive,
            seed=_seed_child(seed, 1),
        )
    return MonteCarloCheck(
        p, hits, int(s.mc_samples), float(s.mc_alpha), estimate, stderr, int(s.importance_samples)
    )


def body_edges(faces: Any) -> np.ndarray:
    """Unique undirected edges ``[E, 2]`` of a triangle mesh's faces ``[F, 3]``."""
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or f.size == 0:
        raise ValueError(f"faces: expected shape [F, 3] with F > 0, got {f.shape}")
    edges = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(edges, axis=0)


def body_collisions(
    env: Environment, vertices: Any, edges: np.ndarray, clearance: float = 0.0
) -> np.ndarray:
    """Whether each body mesh collides with the environment.

    Args:
        env: the environment.
        vertices: ``[B, V, 3]`` m, body vertices of ``B`` shapes (same topology).
        edges: ``[E, 2]`` vertex indices of the body's edges (:func:`body_edges`).
        clearance: a vertex closer than this to the surface collides, m.

    Returns:
        ``[B]`` bool: a vertex not free (outside a cavity, or within ``clearance`` of
        the surface) or an edge crossing the surface. Shapes with NaN vertices (an
        unconverged solve) are reported as not colliding; callers count them apart.
    """
    check_environment(env)
    if not (np.isfinite(clearance) and clearance >= 0):
        raise ValueError(f"clearance={clearance!r}: must be >= 0 m")
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 3:
        raise ValueError(f"vertices: expected shape [B, V, 3], got {v.shape}")
    b, n_v, _ = v.shape
    finite = np.isfinite(v).all(axis=(1, 2))
    out = np.zeros(b, dtype=bool)
    if not finite.any():
        return out
    vf = v[finite]
    flat = vf.reshape(-1, 3)
    if clearance > 0:
        free = env.is_free(flat, clearance)
    elif env.is_closed:
        # A vertex exactly on the surface ends an edge that touches it (caught below),
        # so without a margin only "inside" needs asking, not the (slower) distance.
        free = env.inside(flat)
    else:
        free = np.ones(len(flat), dtype=bool)
    free = free.reshape(len(vf), n_v).all(axis=1)
    starts = vf[:, edges[:, 0]].reshape(-1, 3)
    ends = vf[:, edges[:, 1]].reshape(-1, 3)
    crossed = env.segments_cross(starts, ends).reshape(len(vf), len(edges)).any(axis=1)
    out[finite] = ~free | crossed
    return out


@dataclass
class RolloutResult:
    """The simulated robot driven ``R`` times along ``N`` commanded waypoints.

    Attributes:
        collided: ``[R, N]`` bool, the body mesh collides at the waypoint.
        converged: ``[R, N]`` bool, the rod solver converged (else no shape: not counted).
        effective: ``[R, N, T]`` m, effective displacements on arrival.
        tip_positions: ``[R, N, 3]`` m, base frame (NaN where not converged).
    """

    collided: np.ndarray
    converged: np.ndarray
    effective: np.ndarray
    tip_positions: np.ndarray

    @property
    def n_rollouts(self) -> int:
        return int(self.collided.shape[0])

    @property
    def collision_rate(self) -> float:
        """Share of rollouts that collide at one waypoint or more."""
        return float(self.collided.any(axis=1).mean())

    @property
    def waypoint_rates(self) -> np.ndarray:
        """``[N]`` share of rollouts colliding at each waypoint."""
        return self.collided.mean(axis=0)

    @property
    def interior_collision_rate(self) -> float:
        """Share of rollouts that collide between the endpoints (what optimisation can change)."""
        return (
            float(self.collided[:, 1:-1].any(axis=1).mean()) if self.collided.shape[1] > 2 else 0.0
        )

    def summary(self) -> dict[str, Any]:
        return {
            "n_rollouts": self.n_rollouts,
            "collision_rate": self.collision_rate,
            "interior_collision_rate": self.interior_collision_rate,
            "endpoint_collision_rate": float(self.collided[:, [0, -1]].any(axis=1).mean()),
            "waypoint_rate_max": float(self.waypoint_rates.max()),
            "unconverged": int((~self.converged).sum()),
        }

    def to_dict(self) -> dict[str, Any]:
        return {**self.summary(), "waypoint_rates": self.waypoint_rates.tolist()}


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


def simulate_rollouts(
    robot: Any,
    hysteresis: HysteresisConfig,
    env: Environment,
    waypoints: Any,
    *,
    n_rollouts: int,
    rng: np.random.Generator,
    path_step: float = 1e-4,
    clearance: float = 0.0,
) -> RolloutResult:
    """Roll the path-dependent simulated robot along a commanded trajectory.

    Args:
        robot: a :class:`tdcr_mdn.robot.TendonRobot` (``solve_displacements``,
            ``body_vertices``, ``body_faces``).
        hysteresis: the tendon hysteresis (``conf/uncertainty/*.yaml``); its initial
            state rule (``random``: the start's history is unknown) and trial noise
            apply per rollout.
        env: the environment (robot-base frame).
        waypoints: ``[N, T]`` m, commanded displacements, visited in order along
            straight segments.
        n_rollouts: ``R``, independent rollouts.
        rng: draws the initial hysteresis states and the trial noise.
        path_step: sampling of the commanded segments for the play operators, m.
        clearance: margin a body vertex keeps from the surface, m.

    Returns:
        :class:`RolloutResult`. The rod is solved waypoint by waypoint for all rollouts
        at once, warm-started from the previous waypoint's shapes.
    """
    path = np.asarray(waypoints, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != robot.n_tendons or len(path) < 1:
        raise ValueError(
            f"waypoints: expected shape [N >= 1, {robot.n_tendons}] m, got {path.shape}"
        )
    r = int(n_rollouts)
    if r < 1:
        raise ValueError(f"validation.n_rollouts={n_rollouts}: must be >= 1")
    edges = body_edges(robot.body_faces())
    n, t = path.shape
    hyst = TendonHysteresis(hysteresis, t)
    hyst.reset(np.repeat(path[:1], r, axis=0), rng)
    collided = np.zeros((r, n), dtype=bool)
    converged = np.zeros((r, n), dtype=bool)
    effective = np.empty((r, n, t))
    tips = np.full((r, n, 3), np.nan)
    init = None
    for k in range(n):
        target = np.repeat(path[k : k + 1], r, axis=0)
        if k > 0:
            previous = np.repeat(path[k - 1 : k], r, axis=0)
            hyst.drive(straight_path(previous, target, path_step))
        effective[:, k] = hyst.effective(target, rng)
        # The play can take an effective displacement just past the commanded box.
        sol = robot.solve_displacements(effective[:, k], init=init, check_limits=False)
        ok = _numpy(sol.converged).astype(bool)
        converged[:, k] = ok
        collided[:, k] = body_collisions(env, robot.body_vertices(sol), edges, clearance) & ok
        tips[:, k] = _numpy(sol.positions)[:, -1]
        init = sol if ok.all() else None
    return RolloutResult(collided, converged, effective, tips)
