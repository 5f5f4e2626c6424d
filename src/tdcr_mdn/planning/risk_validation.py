"""Is ``P_robot`` calibrated? Near-contact motions, three predictors, the simulated robot.

:func:`near_contact_paths` draws short commanded motions whose nominal body passes close to
the environment (where the answer is neither 0 nor 1). For every motion three predictors
give a collision probability and the simulated robot gives the observed rate
(``simulated_collision_rate``, the truth):

``robot_risk``
    :meth:`RiskModel.collision_probability` (the whole-shape model).
``point_bound``
    the paper's union bound ``sum_t p_t`` of the MDN's point bounds at the waypoints, read
    as a probability (what the planner used to report beside collision rates).
``cosserat_margin``
    the noise-free Cosserat body with a fixed margin: 1 when the nominal body comes within
    ``margin`` of the environment anywhere along the motion, else 0.

:func:`calibration` scores a predictor against the observed rates: expected calibration
error over probability bins, Brier score, Spearman rank correlation and the share of
motions whose observed rate is above the predictor's 95 % upper limit.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy.stats import binom, spearmanr

from tdcr_mdn.io import atomic_savefig, atomic_write_json
from tdcr_mdn.planning.bound import point_bound, trajectory_point_bound_sum
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.predictor import predict_along
from tdcr_mdn.planning.rollouts import densify_path, simulated_collision_rate
from tdcr_mdn.planning.validation import body_collisions, body_edges
from tdcr_mdn.robot import TendonRobot

log = logging.getLogger(__name__)

PREDICTORS = ("robot_risk", "point_bound", "cosserat_margin")


@dataclass
class PathSetSettings:
    """How validation motions are drawn (``motions:`` of ``conf/risk.yaml``).

    Attributes:
        n_paths: motions per environment.
        n_waypoints: waypoints of each motion (a straight commanded segment).
        span: length of the motion in displacement space, m.
        clearance_range: ``(low, high)`` m, the nominal body's signed clearance at the
            motion's centre (negative: touching) that makes a motion "near contact".
        candidates: random configurations screened per motion kept.
        seed: seeds the draws.
    """

    n_paths: int = 30
    n_waypoints: int = 20
    span: float = 2e-3
    clearance_range: tuple[float, ...] = (-2e-3, 4e-3)
    candidates: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        self.clearance_range = tuple(float(v) for v in self.clearance_range)
        if len(self.clearance_range) != 2 or not self.clearance_range[0] < self.clearance_range[1]:
            raise ValueError(f"motions.clearance_range={self.clearance_range}: need (low < high) m")
        if self.n_paths < 1 or self.n_waypoints < 2 or self.candidates < 1:
            raise ValueError(
                "motions.n_paths >= 1, motions.n_waypoints >= 2, motions.candidates >= 1"
            )
        if not self.span > 0:
            raise ValueError(f"motions.span={self.span}: must be > 0 m")


def body_clearance(robot: TendonRobot, env: Environment, displacements: np.ndarray) -> np.ndarray:
    """``[B]`` m: the nominal body's signed clearance (negative where a vertex is not free);
    NaN where the rod does not converge or a tendon is over its tension limit.

    Under a rule without sides (``soup``) every vertex off the surface counts as free, so a
    body that has passed through a surface would read its vertices' (positive) distance:
    a body with an edge crossing the surface gets ``-inf`` (touching, depth unknown)."""
    sol = robot.solve_displacements(displacements, check_limits=False)
    vertices = np.asarray(robot.body_vertices(sol))
    flat = vertices.reshape(-1, 3)
    signed = np.where(env.is_free(flat, 0.0), env.clearance(flat), -env.clearance(flat))
    out = signed.reshape(vertices.shape[:2]).min(axis=1)
    if not env.is_closed:
        crossing = body_collisions(env, vertices, body_edges(robot.body_faces()), 0.0)
        out = np.where(crossing & (out > 0), -np.inf, out)
    ok = sol.converged.detach().cpu().numpy() & sol.within_limits.detach().cpu().numpy()
    return np.where(ok.astype(bool), out, np.nan)


def near_contact_paths(
    robot: TendonRobot, env: Environment, settings: PathSetSettings
) -> list[np.ndarray]:
    """``n_paths`` straight motions ``[n_waypoints, T]`` m centred on configurations whose
    nominal body clearance lies in ``clearance_range``, spread evenly over that range."""
    rng = np.random.default_rng([settings.seed, 5])
    lo, hi = (np.asarray(x, dtype=np.float64) for x in robot.displacement_limits)
    margin = settings.span / 2
    centres = rng.uniform(
        lo + margin, hi - margin, (settings.n_paths * settings.candidates, len(lo))
    )
    clear = body_clearance(robot, env, centres)
    low, high = settings.clearance_range
    keep = np.flatnonzero((clear >= low) & (clear <= high))
    if len(keep) < settings.n_paths:
        raise ValueError(
            f"{env.name}: only {len(keep)} of {len(centres)} random configurations are near "
            f"contact (clearance in [{low}, {high}] m); raise motions.candidates"
        )
    # an even spread over the clearance range, not the crowd at its far end
    order = keep[np.argsort(clear[keep])]
    chosen = order[np.linspace(0, len(order) - 1, settings.n_paths).round().astype(int)]
    directions = rng.standard_normal((settings.n_paths, len(lo)))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    fraction = np.linspace(-0.5, 0.5, settings.n_waypoints)[:, None]
    return [
        np.clip(centres[c] + settings.span * fraction * u, lo, hi)
        for c, u in zip(chosen, directions, strict=True)
    ]


def cosserat_margin(
    robot: TendonRobot, env: Environment, path: np.ndarray, margin: float, max_body_step: float
) -> float:
    """1.0 when the noise-free body comes within ``margin`` of ``env`` along the dense motion."""
    states = densify_path(robot, path, max_body_step=max_body_step)
    sol = robot.solve_displacements(states, check_limits=False)
    hit = body_collisions(env, robot.body_vertices(sol), body_edges(robot.body_faces()), margin)
    return float(hit.any())


@dataclass
class Calibration:
    """A predictor scored against observed collision rates (see :func:`calibration`)."""

    n: int
    ece: float
    brier: float
    spearman: float
    above_upper: float
    bins: list[dict[str, float]]
    significantly_above: float | None = None
    above_upper_expected: float | None = None
    below_lower: float | None = None
    mean_width: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "ece": self.ece,
            "brier": self.brier,
            "spearman": self.spearman,
            "above_upper_fraction": self.above_upper,
            "significantly_above_fraction": self.significantly_above,
            "above_upper_expected": self.above_upper_expected,
            "below_lower_fraction": self.below_lower,
            "mean_interval_width": self.mean_width,
            "bins": self.bins,
        }


def calibration(
    predicted: Sequence[float],
    observed: Sequence[float],
    *,
    upper: Sequence[float] | None = None,
    lower: Sequence[float] | None = None,
    observed_lower: Sequence[float] | None = None,
    n_observed: Sequence[int] | None = None,
    n_bins: int = 10,
) -> Calibration:
    """Score predictions ``p_i`` against observed rates ``r_i`` (one per motion).

    * ECE: ``sum_b n_b / n |mean p - mean r|`` over equal-width probability bins;
    * Brier: ``mean (p - r)^2 + r (1 - r)``, the Brier score of ``p`` against the
      rollouts' outcomes (a rollout collides with probability ``r``);
    * Spearman: rank correlation of ``p`` and ``r`` (NaN when either is constant);
    * above_upper: share of motions with ``r`` above the predictor's upper limit (its
      95 % interval; the prediction itself when ``upper`` is None);
    * significantly_above: share of motions whose observed rate is above that limit
      beyond its own sampling error: the observed 95 % lower limit (``observed_lower``,
      Clopper-Pearson over the rollouts) above it (None without ``observed_lower``). A
      perfect predictor with a tight interval has ``r`` above it in about half the
      motions from the rollouts' noise alone; this share stays near 2.5 %;
    * above_upper_expected: the above_upper share a predictor would show if its ``p``
      were the robot's rate, with these limits and ``n_observed`` rollouts per motion
      (the mean of ``P(Binomial(n, p) / n > upper)``; None without ``n_observed``): an
      above_upper share near it is the rollouts' noise, one well over it is not;
    * below_lower, mean_width: with the predictor's ``lower`` limits (None without), the
      share of motions with ``r`` below them and the intervals' mean width (an interval
      that holds the rate by being wide everywhere says so here).
    """
    p, r = np.asarray(predicted, dtype=np.float64), np.asarray(observed, dtype=np.float64)
    ok = np.isfinite(p) & np.isfinite(r)
    p, r = p[ok], r[ok]
    u = p if upper is None else np.asarray(upper, dtype=np.float64)[ok]
    lo = None if lower is None else np.asarray(lower, dtype=np.float64)[ok]
    low = None if observed_lower is None else np.asarray(observed_lower, dtype=np.float64)[ok]
    expected = None
    if n_observed is not None and len(p):
        n = np.asarray(n_observed, dtype=np.int64)[ok]
        expected = float(np.mean(binom.sf(np.floor(n * (u + 1e-12)), n, np.clip(p, 0, 1))))
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.digitize(p, edges[1:-1]), 0, n_bins - 1)
    bins = [
        {
            "low": float(edges[b]),
            "high": float(edges[b + 1]),
            "n": int((which == b).sum()),
            "predicted": float(p[which == b].mean()),
            "observed": float(r[which == b].mean()),
        }
        for b in range(n_bins)
        if (which == b).any()
    ]
    ece = sum(b["n"] * abs(b["predicted"] - b["observed"]) for b in bins) / max(len(p), 1)
    constant = len(p) < 2 or np.ptp(p) == 0 or np.ptp(r) == 0
    rho = float("nan") if constant else float(spearmanr(p, r).statistic)
    return Calibration(
        n=len(p),
        ece=float(ece),
        brier=float(np.mean((p - r) ** 2 + r * (1 - r))) if len(p) else float("nan"),
        spearman=rho,
        above_upper=float(np.mean(r > u + 1e-12)) if len(p) else float("nan"),
        bins=bins,
        significantly_above=None if low is None or not len(p) else float(np.mean(low > u + 1e-12)),
        above_upper_expected=expected,
        below_lower=None if lo is None or not len(p) else float(np.mean(r < lo - 1e-12)),
        mean_width=None if lo is None or not len(p) else float(np.mean(u - lo)),
    )


def evaluate_paths(
    paths: Sequence[np.ndarray],
    predictors: dict[str, Callable[[np.ndarray], Any]],
    truth: Callable[[np.ndarray], Any],
    label: str = "motions",
) -> list[dict[str, Any]]:
    """One row per motion: each predictor's ``p`` (and ``lower``/``upper`` when it gives an
    interval) and the truth's ``observed``, ``observed_lower``/``upper``, ``n``,
    ``n_unconverged``."""
    rows, started = [], time.perf_counter()
    for index, path in enumerate(paths):
        if index and index % 25 == 0:
            log.info(
                "%s: %d of %d motions in %.0f s",
                label,
                index,
                len(paths),
                time.perf_counter() - started,
            )
        row: dict[str, Any] = {"path": index, "n_waypoints": len(path)}
        for name, predict in predictors.items():
            estimate = predict(path)
            if hasattr(estimate, "p"):
                row[name] = estimate.p
                row[f"{name}_lower"], row[f"{name}_upper"] = estimate.lower, estimate.upper
            else:
                row[name] = float(estimate)
        observed = truth(path)
        row.update(
            observed=observed.p,
            observed_lower=observed.lower,
            observed_upper=observed.upper,
            n_rollouts=observed.n,
            n_unconverged=observed.n_unconverged,
        )
        rows.append(row)
    return rows


def score(rows: Sequence[dict[str, Any]], names: Sequence[str]) -> dict[str, dict[str, Any]]:
    """:func:`calibration` of every predictor in ``names`` over ``rows``."""
    observed = [r["observed"] for r in rows]
    return {
        name: calibration(
            [r[name] for r in rows],
            observed,
            upper=[r[f"{name}_upper"] for r in rows] if f"{name}_upper" in rows[0] else None,
            lower=[r[f"{name}_lower"] for r in rows] if f"{name}_lower" in rows[0] else None,
            observed_lower=[r["observed_lower"] for r in rows],
            n_observed=[r["n_rollouts"] - r.get("n_unconverged", 0) for r in rows],
        ).to_dict()
        for name in names
        if rows and name in rows[0]
    }


def resolution_check(
    paths: Sequence[np.ndarray],
    predict: Callable[[np.ndarray], Any],
    truth: Callable[[np.ndarray], Any],
    factor: int = 2,
) -> dict[str, Any]:
    """The same motions given with ``factor`` times the waypoints: do the model's and the
    simulated robot's answers agree within their 95 % intervals?"""
    rows = []
    for path in paths:
        fine = np.linspace(path[0], path[-1], factor * len(path))  # the same straight motion
        coarse_p, fine_p = predict(path), predict(fine)
        coarse_t, fine_t = truth(path), truth(fine)
        rows.append(
            {
                "robot_risk": [coarse_p.p, fine_p.p],
                "observed": [coarse_t.p, fine_t.p],
                "robot_risk_agree": _overlap(coarse_p, fine_p),
                "observed_agree": _overlap(coarse_t, fine_t),
            }
        )
    return {
        "n": len(rows),
        "waypoints": [len(paths[0]), factor * len(paths[0])] if paths else [],
        "robot_risk_agree_fraction": float(np.mean([r["robot_risk_agree"] for r in rows])),
        "observed_agree_fraction": float(np.mean([r["observed_agree"] for r in rows])),
        "robot_risk_max_difference": float(
            max(abs(a - b) for a, b in (r["robot_risk"] for r in rows))
        ),
        "rows": rows,
    }


def _overlap(a: Any, b: Any) -> bool:
    return bool(a.lower <= b.upper and b.lower <= a.upper)


def reliability_figure(scores: dict[str, dict[str, Any]], title: str = "") -> Figure:
    """Observed collision rate against the predicted probability, binned, per predictor."""
    fig = Figure(figsize=(5.2, 4.8), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([0, 1], [0, 1], color="0.6", linestyle=":", label="calibrated")
    for name, s in scores.items():
        bins = s["bins"]
        ax.plot(
            [b["predicted"] for b in bins],
            [b["observed"] for b in bins],
            "o-",
            label=f"{name} (ECE {s['ece']:.3f}, Spearman {s['spearman']:.2f})",
        )
    ax.set_xlabel("predicted collision probability")
    ax.set_ylabel("observed collision rate (simulated robot)")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    ax.set_title(title or "reliability of the robot's collision probability", fontsize=9)
    return fig


def scatter_figure(rows: Sequence[dict[str, Any]], names: Sequence[str]) -> Figure:
    """Predicted against observed per motion, with the 95 % intervals, one panel per predictor."""
    fig = Figure(figsize=(4.2 * len(names), 4.0), layout="constrained")
    observed = np.array([r["observed"] for r in rows])
    yerr = np.array(
        [[r["observed"] - r["observed_lower"], r["observed_upper"] - r["observed"]] for r in rows]
    ).T
    for i, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), i + 1)
        p = np.array([r[name] for r in rows])
        xerr = None
        if f"{name}_lower" in rows[0]:
            xerr = np.array(
                [[r[name] - r[f"{name}_lower"], r[f"{name}_upper"] - r[name]] for r in rows]
            ).T
        ax.errorbar(p, observed, xerr=xerr, yerr=yerr, fmt="o", ms=3, alpha=0.6, elinewidth=0.6)
        ax.plot([0, 1], [0, 1], color="0.6", linestyle=":")
        ax.set_xlabel(f"{name}")
        ax.set_ylabel("observed rate")
        ax.set_xlim(-0.02, 1.02)
        ax.set_ylim(-0.02, 1.02)
    fig.suptitle("per motion: predicted probability vs the simulated robot's rate", fontsize=9)
    return fig


# ---------------------------------------------------------------------- one validation
@dataclass
class ValidationRun:
    """What :func:`validate_environment` needs besides the robot and the environment.

    Attributes:
        risk: the risk model (``robot_risk``).
        predict_mixture: ``d [B, T] m -> GaussianMixture``, the MDN (``point_bound``).
        hysteresis: the simulated robot's tendon hysteresis (the truth).
        motions: how the near-contact motions are drawn.
        n_rollouts, n_samples: rollouts of the truth, samples of the model, per motion.
        clearance: m, the collision margin of all three and of the truth.
        margin: m, the Cosserat baseline's fixed margin.
        max_body_step: m, spacing of the checked states.
        resolution_paths: motions re-checked with twice the waypoints.
        seed: seeds the model and the rollouts (per motion: ``seed + index``).
    """

    risk: Any
    predict_mixture: Callable[[np.ndarray], Any]
    hysteresis: Any
    motions: PathSetSettings
    n_rollouts: int = 100
    n_samples: int = 1000
    clearance: float = 0.0
    margin: float = 2e-3
    max_body_step: float = 1e-3
    resolution_paths: int = 6
    seed: int = 0


def validate_environment(
    robot: TendonRobot, env: Environment, run: ValidationRun
) -> dict[str, Any]:
    """Draw the near-contact motions in ``env`` and score the three predictors on them.

    Returns ``{rows, scores, resolution, seconds}`` (rows: :func:`evaluate_paths`; scores:
    :func:`score`; resolution: :func:`resolution_check`).
    """
    started = time.perf_counter()
    paths = near_contact_paths(robot, env, run.motions)
    seeds = iter(range(run.seed, run.seed + 10 * len(paths) + 10))

    def robot_risk(path: np.ndarray) -> Any:
        return run.risk.collision_probability(
            path, env, run.clearance, run.n_samples, next(seeds), run.max_body_step
        )

    def truth(path: np.ndarray) -> Any:
        return simulated_collision_rate(
            robot,
            path,
            env,
            uncertainty=run.hysteresis,
            n_rollouts=run.n_rollouts,
            clearance=run.clearance,
            seed=next(seeds),
            max_body_step=run.max_body_step,
        )

    predictors = {
        "robot_risk": robot_risk,
        "point_bound": lambda p: float(
            trajectory_point_bound_sum(point_bound(predict_along(run.predict_mixture, p), env))
        ),
        "cosserat_margin": lambda p: cosserat_margin(robot, env, p, run.margin, run.max_body_step),
    }
    rows = evaluate_paths(paths, predictors, truth, label=env.name)
    resolution = resolution_check(paths[: run.resolution_paths], robot_risk, truth)
    return {
        "rows": rows,
        "scores": score(rows, PREDICTORS),
        "resolution": resolution,
        "seconds": time.perf_counter() - started,
        "env": {"name": env.name, "triangles": env.n_triangles, "free_space": env.free_space},
    }


def summarize(results: dict[str, dict[str, Any]], **provenance: Any) -> dict[str, Any]:
    """DVC metrics: per environment and pooled over all, each predictor's calibration, the
    resolution check and the costs."""
    rows = [r for res in results.values() for r in res["rows"]]
    pooled = score(rows, PREDICTORS)
    out: dict[str, Any] = {"pooled": pooled, "environments": {}, **provenance}
    for name, res in results.items():
        unconverged = sum(r["n_unconverged"] for r in res["rows"])
        out["environments"][name] = {
            **res["scores"],
            "resolution": {k: v for k, v in res["resolution"].items() if k != "rows"},
            "n_paths": len(res["rows"]),
            "unconverged_rollouts": unconverged,
            "seconds": res["seconds"],
            **res["env"],
        }
    out["n_paths"] = len(rows)
    out["definition"] = (
        "robot_risk: P(the body comes within clearance of the environment (a vertex within "
        "it or not free, or an edge touching the surface) along the dense motion) from the "
        "whole-shape model; point_bound: sum over waypoints of the paper's "
        "bound on P(a point drawn from the MDN's mixture is not free); cosserat_margin: 1 if "
        "the noise-free body comes within margin; observed: the simulated robot's rate"
    )
    return out


def write_results(
    results: dict[str, dict[str, Any]], summary: dict[str, Any], out_dir: Path
) -> list[Path]:
    """The per-motion table (JSON), the reliability diagram and the scatter plot of all
    motions pooled, under ``out_dir``; returns the figure files."""
    rows = [{"environment": name, **r} for name, res in results.items() for r in res["rows"]]
    atomic_write_json(out_dir / "motions.json", rows)
    files = [out_dir / "reliability.png", out_dir / "scatter.png"]
    atomic_savefig(reliability_figure(summary["pooled"]), files[0], dpi=120)
    names = [n for n in PREDICTORS if rows and n in rows[0]]
    atomic_savefig(scatter_figure(rows, names), files[1], dpi=120)
    return files


# the risk stage's headline metrics (tdcr_mdn.headline) of summarize's record: each
# predictor's calibration pooled over the environments
RISK_HEADLINE = {
    f"{predictor}_{score}": f"pooled.{predictor}.{score}"
    for predictor in PREDICTORS
    for score in ("ece", "brier", "spearman")
} | {
    "robot_risk_above_upper_fraction": "pooled.robot_risk.above_upper_fraction",
    "robot_risk_below_lower_fraction": "pooled.robot_risk.below_lower_fraction",
    "robot_risk_mean_interval_width": "pooled.robot_risk.mean_interval_width",
    "motions": "n_paths",
    "unconverged_rollouts": lambda r: sum(
        e.get("unconverged_rollouts", 0) for e in r["environments"].values()
    ),
}
