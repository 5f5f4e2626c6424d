"""The fit's own error: how far a capture's fitted offsets are from its realised ones.

A fitted offset is the robot's realised offset plus the fit's error (a finite, noisy cloud
of points constrains some combinations of the tendons weakly; for a four-tendon robot the
pull of all tendons together, which barely changes the shape, most of all). Trained on
fitted offsets alone, the actuation model's spread would hold that error as if it were
the robot's, and ``P_robot`` would be computed for a robot with more scatter than the real
one.

The error is measured from the captures alone: each of a seeded set of captures is split
into two disjoint random halves of its points and both are fitted. Their difference
``a - b`` has covariance ``2 N`` for a fit error of covariance ``N`` (the halves'
errors are independent and alike), so ``N = E[(a - b)(a - b)^T] / 2``
(:func:`half_difference_covariance`). A half has about half the points of the full cloud
but each fit uses at most ``fit.max_points`` of them (512 of about 880 in the default
data); under pure sampling noise the halves' error would be ``max_points / (n / 2)`` (about
1.2 times) the full fit's, and the simulator's hidden state (a diagnosis only) puts the
full fit's tip error at 0.11 mm per axis against 0.09-0.12 mm from the halves, so ``N`` is
used as it is. Training then maximises the likelihood of the mixture convolved with
``N`` (``ActuationMDN.log_prob(..., noise=N)``) and samples the mixture without it.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Protocol

import numpy as np

from tdcr_mdn.data import DataSplit
from tdcr_mdn.data.captures import capture_clouds
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.inverse import fit_actuation


class FitSettings(Protocol):
    """How captures are fitted (``tdcr_mdn.training.risk.ActuationFitSettings``)."""

    max_points: int
    iterations: int
    robust_scale: float
    max_residual: float
    noise_captures: int


log = logging.getLogger(__name__)


def half_difference_covariance(
    differences: np.ndarray, observed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(N [T, T], pairs [T, T])``: the covariance of one fit's error from the differences
    ``[C, T]`` of two independent fits of each capture (entries valid where ``observed``),
    ``N_jk = sum d_j d_k / (2 n_jk)`` over the ``n_jk`` captures observing both (the
    differences have mean zero: the halves are exchangeable), projected on the positive
    semi-definite matrices. A pair no capture observes gets 0 (no error removed there)."""
    d = np.where(observed, np.asarray(differences, dtype=np.float64), 0.0)
    o = np.asarray(observed, dtype=np.float64)
    pairs = o.T @ o
    n = np.divide(d.T @ d, 2.0 * pairs, out=np.zeros((d.shape[1],) * 2), where=pairs > 0)
    values, vectors = np.linalg.eigh(0.5 * (n + n.T))
    return (vectors * np.clip(values, 0.0, None)) @ vectors.T, pairs.astype(np.int64)


def split_half_noise(
    robot: TendonRobot,
    clouds: list[np.ndarray],
    commanded: np.ndarray,
    candidates: np.ndarray,
    *,
    captures: int,
    max_points: int,
    iterations: int,
    robust_scale: float,
    max_residual: float,
    seed: int,
) -> tuple[np.ndarray | None, dict[str, Any]]:
    """``(N [T, T] m^2 or None, record)``: the fit's error covariance from split-half refits
    of up to ``captures`` of the ``candidates`` (indices into ``clouds`` / ``commanded``),
    fitted like the full captures. Only pairs whose halves both converge within
    ``max_residual`` count, and only the tendons taut in both. None (and a record saying
    why) when fewer than 10 pairs are left."""
    rng = np.random.default_rng([seed, 31])
    rows = np.sort(rng.choice(candidates, size=min(captures, len(candidates)), replace=False))
    halves: list[list[np.ndarray]] = [[], []]
    for r in rows:
        cloud = clouds[r]
        order = rng.permutation(len(cloud))
        half = len(cloud) // 2
        halves[0].append(cloud[order[:half]])
        halves[1].append(cloud[order[half : 2 * half]])
    started = time.perf_counter()
    fits = [
        fit_actuation(
            robot,
            h,
            commanded[rows],
            max_points=max_points,
            iterations=iterations,
            robust_scale=robust_scale,
            seed=seed + i,
        )
        for i, h in enumerate(halves)
    ]
    ok = np.ones(len(rows), dtype=bool)
    for fit in fits:
        ok &= np.asarray(fit.converged, bool) & (np.asarray(fit.residual_rms) <= max_residual)
    observed = ok[:, None] & np.asarray(fits[0].taut, bool) & np.asarray(fits[1].taut, bool)
    record: dict[str, Any] = {
        "method": "split-half refits",
        "captures": int(ok.sum()),
        "tried": len(rows),
        "points_per_half_median": int(np.median([len(h) for h in halves[0]])) if len(rows) else 0,
    }
    if ok.sum() < 10:
        log.warning("fit noise: only %d split-half pairs fitted; not measured", int(ok.sum()))
        return None, {**record, "measured": False}
    difference = np.asarray(fits[0].effective) - np.asarray(fits[1].effective)
    noise, pairs = half_difference_covariance(difference, observed)
    sd = np.sqrt(np.diag(noise))
    log.info(
        "fit noise from %d split-half refits in %.0f s: sd %s mm per tendon",
        int(ok.sum()),
        time.perf_counter() - started,
        np.array2string(1e3 * sd, precision=3),
    )
    return noise, {
        **record,
        "measured": True,
        "observed_pairs": pairs.tolist(),
        "sd_mm": (1e3 * sd).tolist(),
        "sd_mm_max": float(1e3 * sd.max()),
        "largest_sd_mm": float(1e3 * np.sqrt(max(np.linalg.eigvalsh(noise).max(), 0.0))),
        "covariance_mm2": (1e6 * noise).tolist(),
    }


def measure_fit_noise(
    robot: TendonRobot,
    split: DataSplit,
    fitted: tuple[np.ndarray, np.ndarray, np.ndarray],
    usable: np.ndarray,
    settings: FitSettings,
    seed: int,
) -> tuple[np.ndarray | None, dict[str, Any]]:
    """The fit's error covariance (:func:`split_half_noise`) on ``settings.noise_captures``
    of the ``usable [C]`` captures, and its record; ``(None, record)`` for 0 captures.
    ``fitted`` is ``(config [C], trial [C], commanded [C, T] m)`` of the fitted captures,
    which must be ``split``'s."""
    if settings.noise_captures == 0:
        return None, {"measured": False, "captures": 0}
    config, trial, commanded = fitted
    index, clouds = capture_clouds(split)
    if not (np.array_equal(index.configs, config) and np.array_equal(index.trials, trial)):
        raise ValueError(f"{split.path}: the fitted captures are not this split's captures")
    return split_half_noise(
        robot,
        clouds,
        commanded,
        np.flatnonzero(usable),
        captures=settings.noise_captures,
        max_points=settings.max_points,
        iterations=settings.iterations,
        robust_scale=settings.robust_scale,
        max_residual=settings.max_residual,
        seed=seed,
    )
