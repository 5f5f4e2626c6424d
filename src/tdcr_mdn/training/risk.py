"""Train the whole-shape risk model: fit every capture's actuation, learn its distribution.

From a training split alone (point clouds, the trial of every point, the commanded
displacements; never the simulator's hidden states, so imported real captures work the
same):

1. every capture (one trial of one configuration) gets the effective tendon displacements
   whose Cosserat body best explains its cloud (``tdcr_mdn.robot.inverse.fit_actuation``);
2. their offsets from the commanded displacements train an :class:`ActuationMDN`
   (full-batch Adam on the negative log-likelihood, the best epoch on a validation set of
   whole configurations, early stopping). Where the split records each capture's
   commanded approach (``starts.npy``), the model also learns how the offsets follow the
   direction of that motion (the motion memory, ``tdcr_mdn.models.actuation``). Each
   fitted offset carries the fit's own error, measured by split-half refits
   (``tdcr_mdn.training.fit_noise``): the likelihood is that of the mixture convolved
   with it, so the mixture is the robot's own scatter;
3. on the validation configurations (no member trained on them) the error of the
   members' mean offsets is measured (:func:`model_error_covariance`): the ensemble
   carries it, and ``P_robot``'s interval adds it.

:func:`train_risk_model` returns the model and a JSON-ready record of what happened.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tdcr_mdn.data import DataSplit
from tdcr_mdn.data.captures import capture_clouds
from tdcr_mdn.headline import write_record
from tdcr_mdn.io import atomic_open, atomic_savefig
from tdcr_mdn.models.actuation import ActuationEnsemble, ActuationMDN, motion_memory, offset_nll
from tdcr_mdn.models.figures import offsets_figure
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.inverse import fit_actuation
from tdcr_mdn.training.fit_noise import measure_fit_noise, nearest_psd, noise_summary

log = logging.getLogger(__name__)


@dataclass
class ActuationFitSettings:
    """How captures are fitted (``fit:`` of ``conf/train_risk.yaml``).

    Attributes:
        max_points: points per capture used in the fit (seeded subsample).
        iterations: Gauss-Newton / Levenberg-Marquardt iterations.
        robust_scale: scale of the robust point-to-body loss, m (outliers beyond it count less).
        max_residual: captures whose RMS residual exceeds this (m) are left out of training.
        noise_captures: captures refitted as two halves to measure the fit's own error
            (``tdcr_mdn.training.fit_noise``); 0: not measured.
    """

    max_points: int = 512
    iterations: int = 15
    robust_scale: float = 2e-3
    max_residual: float = 3e-3
    noise_captures: int = 256

    def __post_init__(self) -> None:
        if self.max_points < 8 or self.iterations < 1:
            raise ValueError(f"fit.max_points={self.max_points} (>= 8), iterations >= 1")
        if isinstance(self.noise_captures, bool) or self.noise_captures < 0:
            raise ValueError(f"fit.noise_captures={self.noise_captures!r}: must be >= 0")
        if not (self.robust_scale > 0 and self.max_residual > 0):
            raise ValueError("fit.robust_scale and fit.max_residual must be > 0 (m)")


@dataclass
class ActuationTrainSettings:
    """The offset network and its training (``actuation:`` of ``conf/train_risk.yaml``)."""

    n_components: int = 4
    width: int = 64
    depth: int = 2
    activation: str = "silu"
    memory_widths: tuple[float, ...] = (2.5e-4, 5e-4, 1e-3)  # m, one member each
    # each member on a resample of the configurations: off, as the error of the means is
    # measured on held-out configurations instead (model_error_covariance); resampling
    # leaves each member about 63 % of the configurations and a worse fit
    bootstrap: bool = False
    # the likelihood of the fitted offsets is the mixture's convolved with the fit's
    # measured error (fit.noise_captures), so the mixture is the robot's own scatter
    deconvolve: bool = True
    val_seed: int = 0  # which configurations validate (the same for every member)
    lr: float = 1e-2
    weight_decay: float = 0.0
    gradient_clip: float = 1.0
    max_epochs: int = 3000
    patience: int = 200
    val_fraction: float = 0.15

    def __post_init__(self) -> None:
        self.memory_widths = tuple(float(w) for w in self.memory_widths)
        if not self.memory_widths or min(self.memory_widths) <= 0:
            raise ValueError(
                f"actuation.memory_widths={list(self.memory_widths)}: one or more widths > 0 m"
            )
        if not 0.0 < self.val_fraction < 0.5:
            raise ValueError(f"actuation.val_fraction={self.val_fraction}: must be in (0, 0.5)")
        if self.max_epochs < 1 or self.patience < 1 or not self.lr > 0:
            raise ValueError("actuation.max_epochs, patience must be >= 1 and lr > 0")


@dataclass
class FittedCaptures:
    """The fit of every capture of a split.

    Attributes:
        config: ``[C]`` int, the capture's configuration in the split.
        trial: ``[C]`` int, its trial.
        commanded: ``[C, T]`` m.
        effective: ``[C, T]`` m, the fitted effective displacements.
        residual_rms: ``[C]`` m.
        converged: ``[C]`` bool.
        taut: ``[C, T]`` bool, the tendon carries tension in the fitted shape (a slack
            tendon's effective displacement does not show in the cloud).
        starts: ``[C, T]`` m, the commanded start of the capture's approach move, or None
            when the split does not record it.
        covariance: ``[C, T, T]`` m^2, the fit's own estimate of its error covariance (the
            sandwich estimate of ``fit_actuation``; 0 for slack tendons), or None.
        noise_scale: the factor that makes ``covariance`` the fit's real error, measured by
            split-half refits (``tdcr_mdn.training.fit_noise``), or None (not measured).
    """

    config: np.ndarray
    trial: np.ndarray
    commanded: np.ndarray
    effective: np.ndarray
    residual_rms: np.ndarray
    converged: np.ndarray
    taut: np.ndarray
    starts: np.ndarray | None = None
    covariance: np.ndarray | None = None
    noise_scale: float | None = None

    @property
    def fit_noise(self) -> np.ndarray | None:
        """``[C, T, T]`` m^2: each capture's fit error covariance (``noise_scale`` times
        ``covariance``), or None when either is unknown."""
        if self.covariance is None or self.noise_scale is None:
            return None
        return float(self.noise_scale) * self.covariance

    @property
    def offsets(self) -> np.ndarray:
        return self.effective - self.commanded

    def taut_offset_scale(self, rows: np.ndarray) -> np.ndarray:
        """``[T]`` m: the spread of each tendon's offsets over the ``rows`` where it is taut
        (a slack tendon's offset is not observed: the fit reports the value nearest the
        command), 1 um where no row has it taut."""
        offsets, taut = self.offsets[rows], self.taut[rows]
        out = np.full(offsets.shape[1], 1e-6)
        for j in range(len(out)):
            values = offsets[taut[:, j], j]
            if values.size > 1:
                out[j] = values.std() + 1e-7
        return out

    def memory(self, rows: Any, width: float | None) -> np.ndarray | None:
        """``[n, T]``: the motion memory of the captures ``rows`` (an index or a mask) for a
        play of half-width ``width`` m after their approach moves; None for ``width`` None."""
        if width is None:
            return None
        if self.starts is None:
            raise ValueError(
                f"a motion memory of width {width} m needs the captures' approach moves "
                "(starts.npy); this split does not record them"
            )
        return motion_memory(self.commanded[rows], self.starts[rows], width)

    def usable(self, max_residual: float) -> np.ndarray:
        """``[C]`` bool: converged, with an RMS residual within ``max_residual``."""
        return self.converged & (self.residual_rms <= max_residual)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: v for k, v in asdict(self).items() if v is not None}


def captures_of(split: DataSplit) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """``(config [C], trial [C], clouds)``: every (configuration, trial) with points."""
    index, clouds = capture_clouds(split)
    return index.configs, index.trials, clouds


def fit_captures(
    robot: TendonRobot, split: DataSplit, settings: ActuationFitSettings, seed: int = 0
) -> FittedCaptures:
    """Fit the effective displacements of every capture of ``split`` (see the module docs)."""
    config, trial, clouds = captures_of(split)
    commanded = np.asarray(split.configs, dtype=np.float64)[config]
    started = time.perf_counter()
    fit = fit_actuation(
        robot,
        clouds,
        commanded,
        max_points=settings.max_points,
        iterations=settings.iterations,
        robust_scale=settings.robust_scale,
        seed=seed,
    )
    log.info(
        "fitted %d captures in %.0f s: %.0f %% converged, median RMS residual %.2f mm",
        len(clouds),
        time.perf_counter() - started,
        100 * float(np.mean(fit.converged)),
        1e3 * float(np.median(fit.residual_rms)),
    )
    return FittedCaptures(
        config=config,
        trial=trial,
        commanded=commanded,
        effective=np.asarray(fit.effective),
        residual_rms=np.asarray(fit.residual_rms),
        converged=np.asarray(fit.converged, dtype=bool),
        taut=np.asarray(fit.taut, dtype=bool),
        covariance=np.asarray(fit.covariance, dtype=np.float64),
        starts=None
        if split.starts is None
        else np.asarray(split.starts, np.float64)[config, trial],
    )


def _validation_mask(config: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """``[C]`` bool: the captures of a seeded ``fraction`` of the configurations."""
    unique = np.unique(config)
    rng = np.random.default_rng([seed, 11])
    n_val = max(1, round(fraction * len(unique)))
    return np.isin(config, rng.choice(unique, size=n_val, replace=False))


def _bootstrap(config: np.ndarray, train: np.ndarray, seed: int) -> np.ndarray:
    """``[C]`` int repeat counts: a resample with replacement of the training captures'
    configurations (whole configurations, so their trials stay together); validation
    captures keep count 1."""
    rng = np.random.default_rng([seed, 17])
    unique = np.unique(config[train])
    drawn = rng.choice(unique, size=len(unique), replace=True)
    picks = dict(zip(*np.unique(drawn, return_counts=True), strict=True))
    counts = np.array([picks.get(c, 0) for c in config])
    return np.where(train, counts, 1)


def train_member(
    fitted: FittedCaptures,
    settings: ActuationTrainSettings,
    *,
    usable: np.ndarray,
    robot_config: dict[str, Any] | None,
    seed: int,
    memory_width: float | None,
    bootstrap: bool,
    noise: np.ndarray | None = None,
) -> tuple[ActuationMDN, dict[str, Any]]:
    """One member: trained on the ``usable`` captures (resampled by configuration when
    ``bootstrap``), with the motion memory of ``memory_width`` m (None: none), each fitted
    offset's error ``noise [C, T, T]`` m^2 deconvolved (None: none); returns it at its best
    validation epoch and ``{history: {train, val}, best_epoch, best_val_nll, ...}`` (NLL
    in nats per capture of the fitted offsets, in millimetres)."""
    torch.manual_seed(seed)
    # a slack tendon's offset is not observed: the likelihood integrates it out (observed)
    d, offsets, observed = fitted.commanded[usable], fitted.offsets[usable], fitted.taut[usable]
    noise = None if noise is None else noise[usable]
    val = _validation_mask(fitted.config[usable], settings.val_fraction, settings.val_seed)
    repeats = _bootstrap(fitted.config[usable], ~val, seed) if bootstrap else np.ones(len(d), int)
    memory = fitted.memory(usable, memory_width)
    model = ActuationMDN(
        n_tendons=d.shape[1],
        n_components=settings.n_components,
        width=settings.width,
        depth=settings.depth,
        activation=settings.activation,
        input_mean=d[~val].mean(0),
        input_scale=d[~val].std(0) + 1e-6,
        offset_scale=fitted.taut_offset_scale(np.flatnonzero(usable)[~val]),
        robot_config=robot_config,
        memory_width=memory_width,
    )
    rows = {"train": np.repeat(np.flatnonzero(~val), repeats[~val]), "val": np.flatnonzero(val)}
    tensors = {
        name: (
            *(None if x is None else torch.from_numpy(x[r]).float() for x in (d, offsets, memory)),
            torch.from_numpy(observed[r]),
            None if noise is None else torch.from_numpy(noise[r]).float(),
        )
        for name, r in rows.items()
    }
    history = _fit_network(model, tensors, settings)
    record = {
        "history": history,
        "best_epoch": int(np.argmin(history["val"])),
        "best_val_nll": float(np.min(history["val"])),
        "train_captures": len(rows["train"]),
        "val_captures": int(val.sum()),
        "memory_width": memory_width,
        "seed": seed,
    }
    return model.eval(), record


def train_actuation(
    fitted: FittedCaptures,
    settings: ActuationTrainSettings,
    *,
    usable: np.ndarray,
    robot_config: dict[str, Any] | None,
    seed: int = 0,
) -> tuple[ActuationEnsemble, dict[str, Any]]:
    """The ensemble: one member per ``settings.memory_widths`` (every width when the split
    records the approach moves; otherwise as many members without memory), each on its
    own bootstrap resample when ``settings.bootstrap``. Returns it and
    ``{members: [member records], best_val_nll: the members' mean, ...}``."""
    widths = (
        list(settings.memory_widths)
        if fitted.starts is not None
        else [None] * len(settings.memory_widths)
    )
    noise = fitted.fit_noise if settings.deconvolve else None
    members, records = [], []
    for i, width in enumerate(widths):
        member, record = train_member(
            fitted,
            settings,
            usable=usable,
            robot_config=robot_config,
            seed=seed + 100 * i,
            memory_width=width,
            bootstrap=settings.bootstrap and len(widths) > 1,
            noise=noise,
        )
        members.append(member)
        records.append(record)
    # the members' error, on the configurations that validated them (none trained on them)
    val = _validation_mask(fitted.config[usable], settings.val_fraction, settings.val_seed)
    error, n_configs, uninformed = model_error_covariance(
        members, fitted, np.flatnonzero(usable)[val]
    )
    summary = {
        "members": records,
        "best_val_nll": float(np.mean([r["best_val_nll"] for r in records])),
        "memory_widths": [r["memory_width"] for r in records],
        "deconvolved": noise is not None,
        "model_error": {
            "configs": n_configs,
            "uninformed_tendons": uninformed,
            "sd_mm": (1e3 * np.sqrt(np.diag(error))).tolist(),
            "sd_mm_max": float(1e3 * np.sqrt(np.diag(error).max())),
            "covariance_mm2": (1e6 * error).tolist(),
        },
        "units": "nll: nats per capture, offsets in millimetres",
    }
    support = np.unique(fitted.commanded[usable], axis=0)
    return ActuationEnsemble(members, support=support, model_error=error), summary


def model_error_covariance(
    members: list[ActuationMDN], fitted: FittedCaptures, rows: np.ndarray
) -> tuple[np.ndarray, int, list[int]]:
    """``([T, T] m^2, configurations used, tendons not informed)``: how far the members'
    mean offset is from the captures', measured on the captures ``rows`` (configurations
    no member trained on).

    Each capture's residual is its fitted offset less the member's mean offset at its
    commanded displacements and approach (taut tendons only: a slack one is not observed);
    :func:`group_mean_covariance` separates the error every capture of a configuration
    shares from the captures' own scatter. The members' estimates are averaged."""
    d, offsets = fitted.commanded[rows], fitted.offsets[rows]
    estimates, n_configs = [], 0
    for member in members:
        residual = offsets - member.mean_offsets(d, fitted.memory(rows, member.memory_width))
        covariance, n_configs, uninformed = group_mean_covariance(
            residual, fitted.taut[rows], fitted.config[rows]
        )
        estimates.append(covariance)
    return np.mean(estimates, axis=0), n_configs, uninformed


def group_mean_covariance(
    residuals: np.ndarray, observed: np.ndarray, groups: np.ndarray
) -> tuple[np.ndarray, int, list[int]]:
    """``([T, T], groups used, tendons not informed)``: the covariance of an error shared
    within each group, from ``residuals [N, T]`` (entries valid where ``observed [N, T]``)
    of rows in ``groups [N]``.

    The model is ``r_i = b_g + e_i``: ``b_g`` the group's error (covariance ``B``, what this
    returns), ``e_i`` independent scatter within the group (its own covariance ``S_g``). For
    tendons ``j, k`` a group's mean residuals satisfy ``E[m_j m_k] = B_jk + n_jk S_jk /
    (n_j n_k)`` (``n_j``: rows observing ``j``, ``n_jk``: both); ``S_jk`` is estimated from the
    rows observing both (unbiased, ddof 1), so the method of moments ``B_jk = mean_g(m_j m_k
    - n_jk S_jk / (n_j n_k))`` is unbiased over groups with ``n_jk >= 2``. The result is
    projected on the positive semi-definite matrices (negative eigenvalues set to 0). A
    tendon no group observes twice gets the largest variance measured and no correlation
    (conservative); the third value lists such tendons. ValueError when no tendon is."""
    r = np.where(observed, residuals, 0.0)
    o = np.asarray(observed, dtype=np.float64)
    t = r.shape[1]
    total, count, used = np.zeros((t, t)), np.zeros((t, t)), set()
    for g in np.unique(groups):
        rows = groups == g
        rg, og = r[rows], o[rows]
        n = og.sum(0)  # [T]
        both = og.T @ og  # [T, T]: rows observing j and k
        mean = rg.sum(0) / np.maximum(n, 1)
        sum_j = rg.T @ og  # [j, k]: sum of r_j over the rows observing both
        ok = both >= 2
        cross = rg.T @ rg  # sum of r_j r_k over the rows observing both (zeros elsewhere)
        with np.errstate(invalid="ignore", divide="ignore"):
            centred = (cross - sum_j * sum_j.T / both) / (both - 1)
            term = np.outer(mean, mean) - both * centred / np.outer(n, n)
        total[ok] += term[ok]
        count[ok] += 1
        if ok.any():
            used.add(int(g))
    informed = np.diag(count) > 0
    if not informed.any():
        raise ValueError(
            "model error: no tendon is observed twice in any held-out configuration; "
            "more captures per configuration are needed"
        )
    b = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    uninformed = [int(j) for j in np.flatnonzero(~informed)]
    if uninformed:  # conservative: the largest variance measured, no correlation
        b[uninformed, uninformed] = max(float(np.diag(b)[informed].max()), 0.0)
        log.warning(
            "model error: tendons %s observed twice in no held-out configuration; "
            "given the largest variance measured",
            uninformed,
        )
    return nearest_psd(b), len(used), uninformed


def _fit_network(
    model: ActuationMDN,
    data: dict[str, tuple[torch.Tensor | None, ...]],
    s: ActuationTrainSettings,
) -> dict[str, list[float]]:
    """Full-batch Adam with early stopping; the best validation state is restored."""
    optimiser = torch.optim.AdamW(model.parameters(), lr=s.lr, weight_decay=s.weight_decay)
    history: dict[str, list[float]] = {"train": [], "val": []}
    best, best_state, since = float("inf"), None, 0
    for _ in range(s.max_epochs):
        model.train()
        optimiser.zero_grad()
        loss = offset_nll(model, *data["train"])
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), s.gradient_clip)
        optimiser.step()
        model.eval()
        with torch.no_grad():
            val = float(offset_nll(model, *data["val"]))
        history["train"].append(float(loss.detach()))
        history["val"].append(val)
        if val < best - 1e-4:
            best, since = val, 0
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        else:
            since += 1
            if since >= s.patience:
                break
    if best_state is not None:
        model.load_state_dict(best_state)
    return history


def train_risk_model(
    robot: TendonRobot,
    split: DataSplit,
    fit_settings: ActuationFitSettings,
    train_settings: ActuationTrainSettings,
    *,
    robot_config: dict[str, Any] | None,
    seed: int = 0,
    fitted: FittedCaptures | None = None,
) -> tuple[ActuationMDN, FittedCaptures, dict[str, Any]]:
    """Fit the captures (unless ``fitted`` is given) and train the offset network.

    Returns the model, the fits and a record: the fit's statistics (captures, converged and
    usable shares, residual quantiles, offset spread per tendon) and the training's.
    """
    fitted = fitted if fitted is not None else fit_captures(robot, split, fit_settings, seed)
    usable = fitted.usable(fit_settings.max_residual)
    if usable.sum() < 10:
        raise ValueError(
            f"{split.path}: only {int(usable.sum())} of {len(usable)} captures fitted within "
            f"fit.max_residual={fit_settings.max_residual} m; nothing to learn from"
        )
    fitted.noise_scale, noise_record = measure_fit_noise(
        robot, split, (fitted.config, fitted.trial, fitted.commanded), usable, fit_settings, seed
    )
    if fitted.fit_noise is not None:
        noise_record.update(noise_summary(fitted.fit_noise[usable], fitted.taut[usable]))
    model, training = train_actuation(
        fitted, train_settings, usable=usable, robot_config=robot_config, seed=seed
    )
    offsets = np.where(fitted.taut, fitted.offsets, np.nan)[usable]  # the observed ones
    record = {
        "fit": {
            "captures": len(usable),
            "converged_fraction": float(fitted.converged.mean()),
            "usable_fraction": float(usable.mean()),
            "residual_rms_mm": {
                q: 1e3 * float(np.quantile(fitted.residual_rms[fitted.converged], v))
                for q, v in (("median", 0.5), ("p90", 0.9))
            },
            "offset_rms_mm": (1e3 * np.sqrt(np.nanmean(offsets**2, axis=0))).tolist(),
            "slack_fraction": float(1.0 - fitted.taut[usable].mean()),
            "noise": noise_record,
        },
        "training": training,
    }
    return model, fitted, record


def sampled_offsets(
    model: ActuationEnsemble, fitted: FittedCaptures, seed: int, noise: np.ndarray | None
) -> np.ndarray:
    """``[C, T]`` m: one sample of the first member per capture (at its commanded
    displacements and, with a memory, its approach move) plus a draw of its fit's error
    ``noise [C, T, T]`` m^2 (None: none), for comparing with the fits."""
    member = model.members[0]
    rng = np.random.default_rng(seed)
    n, t = len(fitted.commanded), member.n_tendons
    memory = fitted.memory(slice(None), member.memory_width)
    out = member.sample_each(fitted.commanded, rng.random(n), rng.standard_normal((n, t)), memory)
    if noise is None:
        return out
    values, vectors = np.linalg.eigh(noise)  # a square root of each (PSD) covariance
    root = vectors * np.sqrt(np.clip(values, 0.0, None))[:, None, :]
    return out + np.einsum("cij,cj->ci", root, rng.standard_normal((n, t)))


def summary_record(record: dict[str, Any]) -> dict[str, Any]:
    """The training record without the per-epoch curves (for the DVC metrics file)."""
    training = dict(record["training"])
    training["members"] = [
        {k: v for k, v in m.items() if k != "history"} for m in training["members"]
    ]
    return {**record, "training": training}


def write_outputs(
    model: ActuationEnsemble,
    fitted: FittedCaptures,
    record: dict[str, Any],
    *,
    model_file: str | os.PathLike[str],
    fits_file: str | os.PathLike[str],
    figure_file: str | os.PathLike[str],
    max_residual: float,
    seed: int,
) -> None:
    """The trained ensemble, the fitted captures (npz) and the offsets figure (atomic)."""
    model.save(model_file)
    with atomic_open(fits_file, "wb") as f:
        np.savez(f, allow_pickle=False, **fitted.arrays())
    usable = fitted.usable(max_residual)
    noise = fitted.fit_noise if record["training"]["deconvolved"] else None
    sampled = sampled_offsets(model, fitted, seed, noise)
    history = record["training"]["members"][0]["history"]
    figure = offsets_figure(fitted.offsets[usable], sampled[usable], history)
    atomic_savefig(figure, figure_file, dpi=110)


# the train_risk stage's headline metrics (tdcr_mdn.headline) of summary_record's record
RISK_MODEL_HEADLINE = {
    "captures": "fit.captures",
    "converged_fraction": "fit.converged_fraction",
    "usable_fraction": "fit.usable_fraction",
    "slack_fraction": "fit.slack_fraction",
    "residual_rms_mm_median": "fit.residual_rms_mm.median",
    "residual_rms_mm_p90": "fit.residual_rms_mm.p90",
    "best_val_nll": "training.best_val_nll",
    "fit_noise_sd_mm": "fit.noise.sd_mm_max",
    "model_error_sd_mm": "training.model_error.sd_mm_max",
    "members": lambda r: len(r["training"]["members"]),
}


def write_summary(path: str | os.PathLike[str], summary: dict[str, Any]) -> Path:
    """The summary record at ``path`` and its headline (``metrics/`` beside it)."""
    return write_record(path, summary, RISK_MODEL_HEADLINE)
