"""Lowering a trajectory's point bound by moving one waypoint at a time.

The objective is a waypoint bound ``bound_fn`` (in the plan stage the point bound of the
model's prediction, :func:`tdcr_mdn.planning.point_bound`) and the trajectory's paper
form ``1 - prod(1 - p)`` (:func:`tdcr_mdn.planning.bound.trajectory_point_bound`).
Bayesian optimisation, one waypoint per iteration: each iteration picks an
intermediate waypoint (with probability proportional to its bound), samples candidate
replacements in a box of half-width ``radius`` around it, keeps the valid ones, scores
them with a GP surrogate of the log bound (botorch ``SingleTaskGP``) and the
probability-of-improvement acquisition against the waypoint's current bound, checks
the best candidate's motions to its neighbours, evaluates its bound (the only bound
computed in the iteration) and keeps it if the bound improves. Replacing waypoint
``t`` changes the trajectory bound ``1 - prod(1 - p)`` (and the union form ``sum p``)
only through ``p_t``, so neither ever gets worse.

``method="random"`` is the baseline with the same loop and evaluation count: the
candidate is drawn at random among the valid ones instead of by the acquisition.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from botorch.acquisition.analytic import ProbabilityOfImprovement
from botorch.exceptions.warnings import OptimizationWarning
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.transforms.outcome import Standardize
from gpytorch.mlls import ExactMarginalLogLikelihood

from tdcr_mdn.planning.bound import trajectory_point_bound
from tdcr_mdn.planning.prm import ConfigurationValidity

METHODS = ("bo", "random")
# Bounds below this are treated as equal in the GP's log scale.
_LOG_FLOOR = 1e-12


@dataclass
class OptimizationResult:
    """Outcome of :func:`optimize_trajectory`.

    Attributes:
        waypoints: ``[N, T]`` m, the optimised trajectory (same endpoints).
        waypoint_bounds: ``[N]`` bound of each waypoint (``bound_fn``: the point bound in
            the plan stage).
        history: ``[n_iterations + 1]`` trajectory bound ``1 - prod(1 - p)`` before the
            first iteration and after each one (non-increasing).
        accepted: ``[n_iterations]`` whether the iteration replaced its waypoint.
        n_evaluations: bound evaluations made by the iterations (one per iteration that
            found a valid candidate).
        method: ``"bo"`` or ``"random"``.
    """

    waypoints: np.ndarray
    waypoint_bounds: np.ndarray
    history: np.ndarray
    accepted: np.ndarray
    n_evaluations: int
    method: str
    picked: list[int] = field(default_factory=list)

    @property
    def initial_bound(self) -> float:
        return float(self.history[0])

    @property
    def final_bound(self) -> float:
        return float(self.history[-1])


class _Surrogate:
    """GP of the log bound over normalised displacements, refitted every ``refit_every`` calls.

    Between refits the hyperparameters are kept and the GP is only conditioned on the
    new data (exact, cheap); a refit maximises the marginal likelihood (L-BFGS, at most
    ``max_fit_iterations`` steps).
    """

    def __init__(self, refit_every: int, max_fit_iterations: int, seed: int) -> None:
        self.refit_every = max(int(refit_every), 1)
        self.max_fit_iterations = int(max_fit_iterations)
        self.seed = seed
        self.calls = 0
        self.hyperparameters: dict[str, torch.Tensor] | None = None

    def probability_of_improvement(
        self, train_x: np.ndarray, train_y: np.ndarray, candidates: np.ndarray, best: float
    ) -> np.ndarray:
        """PI of ``f(x) < best`` at ``candidates [C, T]`` given data ``[n, T]``, ``[n]``."""
        x = torch.from_numpy(train_x)
        y = torch.from_numpy(train_y)[:, None]
        with torch.random.fork_rng():
            torch.manual_seed(self.seed + self.calls)
            model = SingleTaskGP(x, y, outcome_transform=Standardize(m=1))
            refit = self.hyperparameters is None or self.calls % self.refit_every == 0
            if refit:
                mll = ExactMarginalLogLikelihood(model.likelihood, model)
                with warnings.catch_warnings():
                    # Stopping at the iteration cap still ranks candidates well.
                    warnings.simplefilter("ignore", OptimizationWarning)
                    fit_gpytorch_mll(
                        mll, optimizer_kwargs={"options": {"maxiter": self.max_fit_iterations}}
                    )
                self.hyperparameters = {
                    k: v.detach().clone()
                    for k, v in model.state_dict().items()
                    if not k.startswith("outcome_transform")
                }
            else:
                model.load_state_dict(self.hyperparameters, strict=False)
            model.eval()
            acquisition = ProbabilityOfImprovement(model, best_f=best, maximize=False)
            with torch.no_grad():
                pi = acquisition(torch.from_numpy(candidates)[:, None, :])
        self.calls += 1
        return pi.numpy().astype(np.float64)


def optimize_trajectory(
    waypoints: Any,
    *,
    bound_fn: Callable[[np.ndarray], Any],
    validity: ConfigurationValidity,
    lower: Any,
    upper: Any,
    n_iterations: int = 50,
    n_candidates: int = 256,
    radius: float = 0.004,
    method: str = "bo",
    max_motion_checks: int = 16,
    refit_every: int = 5,
    max_fit_iterations: int = 50,
    seed: int = 0,
    initial_bounds: Any = None,
) -> OptimizationResult:
    """Lower the trajectory's bound ``1 - prod(1 - p)`` by replacing intermediate waypoints.

    Args:
        waypoints: ``[N, T]`` m, a valid trajectory (N >= 3; endpoints stay fixed).
        bound_fn: ``d [B, T] m -> [B]`` waypoint bounds (e.g. the point bound of the
            model's prediction).
        validity: state and motion validity (the trajectory must stay valid).
        lower, upper: ``[T]`` displacement limits, m.
        n_iterations: iterations (each evaluates at most one bound).
        n_candidates: candidates sampled around the picked waypoint per iteration.
        radius: half-width of the sampling box, m of displacement.
        method: ``"bo"`` (GP + probability of improvement) or ``"random"`` (baseline).
        max_motion_checks: candidates tried, best first, until one has valid motions.
        refit_every: GP hyperparameters are refitted every this many iterations (in
            between the GP is conditioned on the new data with the last ones).
        max_fit_iterations: L-BFGS iterations per hyperparameter fit.
        seed: seeds the waypoint choice, the candidates and the GP fit.
        initial_bounds: ``[N]`` bounds of ``waypoints`` if already known.

    Returns:
        :class:`OptimizationResult`.
    """
    path, lower, upper = _checked_problem(
        waypoints, lower, upper, method, radius, n_candidates, n_iterations
    )
    bounds = (
        np.asarray(bound_fn(path), dtype=np.float64)
        if initial_bounds is None
        else np.array(initial_bounds, dtype=np.float64)
    ).reshape(len(path))
    search = _Search(path, bounds, lower, upper - lower)
    rng = np.random.default_rng(seed)
    history = [float(trajectory_point_bound(bounds))]
    accepted: list[bool] = []
    picked: list[int] = []
    inner = np.arange(1, len(path) - 1)
    surrogate = _Surrogate(refit_every, max_fit_iterations, seed=seed * 100_003)
    for _ in range(int(n_iterations)):
        t = _pick_waypoint(rng, bounds, inner)
        picked.append(t)
        cands = _valid_candidates(rng, path[t], radius, int(n_candidates), lower, upper, validity)
        order = search.candidate_order(cands, t, surrogate if method == "bo" else None, rng)
        chosen = _first_connected(
            cands[order[: int(max_motion_checks)]], validity, path[t - 1], path[t + 1]
        )
        accepted.append(chosen is not None and search.try_waypoint(t, chosen, bound_fn))
        history.append(float(trajectory_point_bound(bounds)))
    return OptimizationResult(
        waypoints=path,
        waypoint_bounds=bounds,
        history=np.asarray(history),
        accepted=np.asarray(accepted, dtype=bool),
        n_evaluations=search.n_evaluations,
        method=method,
        picked=picked,
    )


@dataclass
class _Search:
    """A trajectory under optimisation (``path [N, T]`` m and its waypoint ``bounds [N]``,
    both updated in place) and the surrogate's data: normalised displacements
    ``(d - lower) / span`` and log bounds of every evaluated configuration."""

    path: np.ndarray
    bounds: np.ndarray
    lower: np.ndarray
    span: np.ndarray
    n_evaluations: int = 0

    def __post_init__(self) -> None:
        self.train_x = list((self.path - self.lower) / self.span)
        self.train_y = list(np.log(self.bounds + _LOG_FLOOR))

    def candidate_order(
        self,
        candidates: np.ndarray,
        t: int,
        surrogate: _Surrogate | None,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """Indices of ``candidates [C, T]``, best first: by probability of improving
        waypoint ``t`` under the surrogate, or at random without one."""
        # A flat data set (e.g. every bound at the floor) gives the GP nothing to rank
        # by; the iteration then falls back to a random order, like the baseline.
        if surrogate is not None and len(candidates) and np.ptp(self.train_y) > 1e-9:
            pi = surrogate.probability_of_improvement(
                np.asarray(self.train_x),
                np.asarray(self.train_y),
                (candidates - self.lower) / self.span,
                best=float(np.log(self.bounds[t] + _LOG_FLOOR)),
            )
            return np.argsort(-pi, kind="stable")
        return rng.permutation(len(candidates))

    def try_waypoint(
        self, t: int, candidate: np.ndarray, bound_fn: Callable[[np.ndarray], Any]
    ) -> bool:
        """Evaluate ``candidate``'s bound and replace waypoint ``t`` if it is lower."""
        p_new = float(np.asarray(bound_fn(candidate[None]), dtype=np.float64).reshape(1)[0])
        self.n_evaluations += 1
        self.train_x.append((candidate - self.lower) / self.span)
        self.train_y.append(np.log(p_new + _LOG_FLOOR))
        if p_new < self.bounds[t]:
            self.path[t] = candidate
            self.bounds[t] = p_new
            return True
        return False


def _checked_problem(
    waypoints: Any,
    lower: Any,
    upper: Any,
    method: str,
    radius: float,
    n_candidates: int,
    n_iterations: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The trajectory ``[N, T]`` (a copy) and the limits ``[T]`` as float64, checked."""
    if method not in METHODS:
        raise ValueError(f"method={method!r}: allowed are {METHODS}")
    path = np.array(waypoints, dtype=np.float64)
    lower = np.asarray(lower, dtype=np.float64).reshape(-1)
    upper = np.asarray(upper, dtype=np.float64).reshape(-1)
    if path.ndim != 2 or path.shape[1] != lower.size or len(path) < 3:
        raise ValueError(
            f"waypoints: expected [N >= 3, {lower.size}] (interpolate a shorter path), "
            f"got {path.shape}"
        )
    if not (radius > 0 and n_candidates >= 1 and n_iterations >= 0):
        raise ValueError(
            f"radius={radius}, n_candidates={n_candidates}, n_iterations={n_iterations}: "
            "need radius > 0, n_candidates >= 1, n_iterations >= 0"
        )
    return path, lower, upper


def _pick_waypoint(rng: np.random.Generator, bounds: np.ndarray, inner: np.ndarray) -> int:
    """An intermediate waypoint, drawn with probability proportional to its bound."""
    weights = bounds[inner] + 1e-300
    return int(rng.choice(inner, p=weights / weights.sum()))


def _valid_candidates(
    rng: np.random.Generator,
    centre: np.ndarray,
    radius: float,
    n_candidates: int,
    lower: np.ndarray,
    upper: np.ndarray,
    validity: ConfigurationValidity,
) -> np.ndarray:
    """The valid ones of ``n_candidates`` uniform draws in the box of half-width ``radius``
    around ``centre`` (clipped to the limits): ``[C, T]`` m."""
    cands = centre + rng.uniform(-radius, radius, (n_candidates, lower.size))
    cands = np.clip(cands, lower, upper)
    return cands[validity.states_valid(cands)]


def _first_connected(
    candidates: np.ndarray,
    validity: ConfigurationValidity,
    previous: np.ndarray,
    following: np.ndarray,
) -> np.ndarray | None:
    """The first candidate whose motions from ``previous`` and to ``following`` are valid."""
    for c in candidates:
        if validity.motion_valid(previous, c) and validity.motion_valid(c, following):
            return c
    return None
