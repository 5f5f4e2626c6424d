"""The fit's own error: how far a capture's fitted offsets are from its realised ones.

A fitted offset is the robot's realised offset plus the fit's error (a finite, noisy cloud
of points constrains some combinations of the tendons weakly; for a four-tendon robot the
pull of all tendons together, which barely changes the shape, most of all). Trained on
fitted offsets alone, the actuation model's spread would hold that error as if it were
the robot's, and ``P_robot`` would be computed for a robot with more scatter than the real
one.

How large the error is differs from capture to capture (by about 7 times between the 10th
and 90th percentiles in the default data: the bend, the slack tendons and what the cameras
see change what the cloud constrains). The fit estimates it for each capture, the sandwich
covariance ``G`` of ``tdcr_mdn.robot.inverse.fit_actuation``; that estimate treats the
points' errors as independent and reads about half the real error. The scale is measured
from the captures alone: each of a seeded set of captures is split into two disjoint
random halves of its points and both are fitted. Their difference ``a - b`` has
covariance ``c (G_a + G_b)`` when each fit's error is ``c G`` (the halves' errors are
independent), so ``c`` is the mean of ``(a - b)^T (G_a + G_b)^-1 (a - b)`` per tendon
compared (:func:`sandwich_scale`). A capture's fit error is then ``c G`` (its full fit's
``G``): training maximises the likelihood of the mixture convolved with it
(``ActuationMDN.log_prob(..., noise=c G)``) and samples the mixture without it.
:func:`half_difference_covariance` gives the average error covariance the same pairs
measure, for the record. On the simulated lab (where the hidden state gives the true
error: a diagnosis only, ``tests/training/test_fit_noise.py``) both agree with the full
fit's error about its mean.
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
    return nearest_psd(n), pairs.astype(np.int64)


def nearest_psd(matrix: np.ndarray) -> np.ndarray:
    """The symmetric part of ``matrix`` with its negative eigenvalues set to 0 (the nearest
    positive semi-definite matrix in the Frobenius norm)."""
    values, vectors = np.linalg.eigh(0.5 * (matrix + matrix.T))
    return (vectors * np.clip(values, 0.0, None)) @ vectors.T


def sandwich_scale(
    differences: np.ndarray, covariances: np.ndarray, observed: np.ndarray
) -> tuple[float, int]:
    """``(c, entries)``: the factor by which the fits' own covariance estimates ``G`` must
    be multiplied to be their errors' covariance, from the differences ``[C, T]`` of two
    independent fits of each capture and the sum of their estimates ``covariances [C, T,
    T]`` (``G_a + G_b``), over the entries ``observed [C, T]``: ``c = sum_b d_b^T (G_a +
    G_b)^-1 d_b / sum_b n_b`` (each block restricted to its ``n_b`` observed entries; a
    block whose estimate is singular is left out)."""
    total, entries = 0.0, 0
    for d, g, o in zip(differences, covariances, observed, strict=True):
        if not o.any():
            continue
        block = g[np.ix_(o, o)]
        if np.linalg.eigvalsh(block).min() <= 0:  # singular: nothing to scale
            continue
        total += float(d[o] @ np.linalg.solve(block, d[o]))
        entries += int(o.sum())
    return (total / entries if entries else float("nan")), entries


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
) -> tuple[float | None, dict[str, Any]]:
    """``(c or None, record)``: the scale of the fit's covariance estimate
    (:func:`sandwich_scale`) from split-half refits of up to ``captures`` of the
    ``candidates`` (indices into ``clouds`` / ``commanded``), fitted like the full captures.
    Only pairs whose halves both converge within ``max_residual`` count, and only the
    tendons taut in both. None (and a record saying why) when fewer than 10 pairs are
    left."""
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
    estimates = np.asarray(fits[0].covariance) + np.asarray(fits[1].covariance)
    scale, entries = sandwich_scale(difference, estimates, observed)
    average, _ = half_difference_covariance(difference, observed)
    log.info(
        "fit noise from %d split-half refits in %.0f s: %.2f times the fit's own estimate",
        int(ok.sum()),
        time.perf_counter() - started,
        scale,
    )
    return scale, {
        **record,
        "measured": True,
        "entries": entries,
        "scale": scale,
        "split_half_sd_mm": (1e3 * np.sqrt(np.diag(average))).tolist(),
        "split_half_covariance_mm2": (1e6 * average).tolist(),
    }


def measure_fit_noise(
    robot: TendonRobot,
    split: DataSplit,
    fitted: tuple[np.ndarray, np.ndarray, np.ndarray],
    usable: np.ndarray,
    settings: FitSettings,
    seed: int,
) -> tuple[float | None, dict[str, Any]]:
    """The scale of the fit's covariance estimate (:func:`split_half_noise`) on
    ``settings.noise_captures`` of the ``usable [C]`` captures, and its record; ``(None,
    record)`` for 0 captures. ``fitted`` is ``(config [C], trial [C], commanded [C, T] m)``
    of the fitted captures, which must be ``split``'s."""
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


def noise_summary(noise: np.ndarray, observed: np.ndarray) -> dict[str, Any]:
    """The per-capture fit errors ``noise [C, T, T]`` m^2 at a glance: each tendon's RMS
    standard deviation over the captures observing it, and its 10th-90th percentiles (mm)."""
    variances = np.diagonal(noise, axis1=1, axis2=2)
    sd = [np.sqrt(variances[observed[:, j], j]) for j in range(noise.shape[1])]
    rms = [float(1e3 * np.sqrt(np.mean(s**2))) if s.size else 0.0 for s in sd]
    return {
        "sd_mm": rms,
        "sd_mm_max": max(rms),
        "sd_mm_p10": [float(1e3 * np.quantile(s, 0.1)) if s.size else 0.0 for s in sd],
        "sd_mm_p90": [float(1e3 * np.quantile(s, 0.9)) if s.size else 0.0 for s in sd],
    }
