"""Path dependence in the tendons: a Prandtl-Ishlinskii sum of play (backlash) operators.

Friction between a tendon and the disk holes, and slack take-up, mean the displacement the
backbone feels lags the commanded one, by an amount that depends on the direction of the last
motion. Per tendon the effective displacement is::

    d_eff = w_0 d + sum_j w_j y_j + eps,     y_j = play_{r_j}(d)  (running along the path),

    play_r: y_k = min(d_k + r, max(d_k - r, y_{k-1}))

where ``r_j`` are play half-widths (m), ``w_j >= 0`` with ``w_0 + sum_j w_j = 1`` (so a large
monotone move is followed one-to-one once every play band has been taken up), and ``eps`` is
Gaussian trial-to-trial noise (m). Approaching a target from below leaves every ``y_j`` at
``d - r_j``; approaching from above leaves it at ``d + r_j``. The two approaches therefore
differ by ``2 sum_j w_j r_j`` in effective displacement: a few tenths of a millimetre gives a
few millimetres at the tip of the 0.2 m robot.

The operator state ``[B, T, J]`` (one play output per trial, tendon and band) is cheap numpy;
only the effective displacement at arrival goes to the rod solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INITIAL_STATES = ("random", "centred")


@dataclass
class HysteresisConfig:
    """Tendon hysteresis magnitudes (all lengths in metres); the schema of
    ``conf/uncertainty/*.yaml`` (registered as ``uncertainty/schema``).

    Attributes:
        name: label of the model (``none``, ``hysteresis``).
        play_half_widths: ``r_j`` [J] m, half-width of each play band; empty = no hysteresis.
        play_weights: ``w_j`` [J], weight of each play operator (>= 0).
        direct_weight: ``w_0``, weight of the play-free term; ``w_0 + sum w_j`` must be 1.
        tendon_scale: [T] factor on every ``r_j`` per tendon (a longer, helical tendon rubs
            more), or empty for 1 on every tendon.
        trial_noise_std: std of the Gaussian added to each tendon's effective displacement at
            each arrival (m): unmodelled friction scatter, tendon creep, encoder resolution.
        initial_state: ``random``: before the first move each play output is uniform in
            ``[d - r, d + r]`` (the start's history is unknown); ``centred``: ``y = d``.
    """

    name: str = "none"
    play_half_widths: tuple[float, ...] = ()
    play_weights: tuple[float, ...] = ()
    direct_weight: float = 1.0
    tendon_scale: tuple[float, ...] = ()
    trial_noise_std: float = 0.0
    initial_state: str = "centred"

    def __post_init__(self) -> None:
        for key in ("play_half_widths", "play_weights", "tendon_scale"):
            setattr(self, key, tuple(float(v) for v in getattr(self, key)))
        r = self.thresholds
        w = np.asarray(self.play_weights, dtype=np.float64)
        if r.shape != w.shape:
            raise ValueError(
                f"uncertainty.play_weights has {w.size} entries, play_half_widths has {r.size}: "
                "they must match"
            )
        if (r < 0).any() or not np.isfinite(r).all():
            raise ValueError(f"uncertainty.play_half_widths={r.tolist()}: must be finite, >= 0 m")
        if (w < 0).any() or self.direct_weight < 0:
            raise ValueError(
                f"uncertainty weights play_weights={w.tolist()}, direct_weight="
                f"{self.direct_weight}: must be >= 0"
            )
        total = float(w.sum()) + float(self.direct_weight)
        if abs(total - 1.0) > 1e-9:
            raise ValueError(
                f"uncertainty: direct_weight + sum(play_weights) = {total:.6g}, must be 1 "
                "(a different sum is a gain error, not hysteresis)"
            )
        scale = np.asarray(self.tendon_scale, dtype=np.float64)
        if (scale < 0).any() or not np.isfinite(scale).all():
            raise ValueError(f"uncertainty.tendon_scale={scale.tolist()}: must be finite, >= 0")
        if not np.isfinite(self.trial_noise_std) or self.trial_noise_std < 0:
            raise ValueError(
                f"uncertainty.trial_noise_std={self.trial_noise_std}: must be finite, >= 0 m"
            )
        if self.initial_state not in INITIAL_STATES:
            raise ValueError(
                f"uncertainty.initial_state={self.initial_state!r}: allowed {INITIAL_STATES}"
            )

    @property
    def thresholds(self) -> np.ndarray:
        """The play half-widths ``r_j`` as an array ``[J]`` m."""
        return np.asarray(self.play_half_widths, dtype=np.float64).reshape(-1)

    @property
    def deterministic(self) -> bool:
        """True when the effective displacement equals the commanded one, whatever the path."""
        no_play = not self.thresholds.size or not (np.asarray(self.play_weights) > 0).any()
        return no_play and self.trial_noise_std == 0.0

    def half_widths(self, n_tendons: int) -> np.ndarray:
        """Play half-widths per tendon and band: ``[T, J]`` m."""
        if self.tendon_scale and len(self.tendon_scale) != n_tendons:
            raise ValueError(
                f"uncertainty.tendon_scale has {len(self.tendon_scale)} entries for a robot with "
                f"{n_tendons} tendons"
            )
        scale = np.asarray(self.tendon_scale or (1.0,) * n_tendons, dtype=np.float64)
        return scale[:, None] * self.thresholds[None, :]

    def direction_gap(self, n_tendons: int) -> np.ndarray:
        """``[T]`` m: effective-displacement difference between approaching from above and below."""
        return 2.0 * self.half_widths(n_tendons) @ np.asarray(self.play_weights, dtype=np.float64)


class TendonHysteresis:
    """Stateful per-tendon play operators for a batch of trials.

    ``state`` holds the play outputs ``[B, T, J]`` (m). Typical use::

        hyst = TendonHysteresis(config, n_tendons=4)
        hyst.reset(start, rng)        # start [B, T] m
        hyst.drive(path)              # path [B, K, T] m, commanded displacements in order
        d_eff = hyst.effective(path[:, -1], rng)   # [B, T] m, what the backbone feels
    """

    def __init__(self, config: HysteresisConfig, n_tendons: int) -> None:
        self.config = config
        self.n_tendons = int(n_tendons)
        self.r = config.half_widths(self.n_tendons)  # [T, J]
        self.w = np.asarray(config.play_weights, dtype=np.float64)  # [J]
        self.state: np.ndarray | None = None

    def _check(self, name: str, d: np.ndarray, ndim: int) -> np.ndarray:
        d = np.asarray(d, dtype=np.float64)
        if d.ndim != ndim or d.shape[-1] != self.n_tendons:
            shape = "[B, T]" if ndim == 2 else "[B, K, T]"
            raise ValueError(
                f"{name} has shape {d.shape}, expected {shape} with T = {self.n_tendons}"
            )
        if not np.isfinite(d).all():
            raise ValueError(f"{name} contains NaN or infinite displacements")
        if self.state is not None and ndim == 3 and d.shape[0] != self.state.shape[0]:
            raise ValueError(f"{name} has batch {d.shape[0]}, state has {self.state.shape[0]}")
        return d

    def reset(self, start: np.ndarray, rng: np.random.Generator | None = None) -> None:
        """Set the play state for trials that start at ``start`` [B, T] m."""
        start = self._check("start", start, 2)
        y = np.repeat(start[:, :, None], self.r.shape[1], axis=2)
        if self.config.initial_state == "random" and self.r.size:
            if rng is None:
                raise ValueError("initial_state='random' needs an rng")
            y = y + self.r[None] * rng.uniform(-1.0, 1.0, size=y.shape)
        self.state = y

    def drive(self, path: np.ndarray) -> np.ndarray:
        """Run the play operators along ``path`` [B, K, T] m; return the play outputs at the end.

        Returns ``[B, T, J]`` m (also kept as ``state``). Along a segment that is monotone
        in every tendon (a straight line in displacement space) the result does not depend
        on how finely the path is sampled.
        """
        if self.state is None:
            raise ValueError("drive() before reset(): the play state is undefined")
        path = self._check("path", path, 3)
        y = self.state
        r = self.r[None]
        for k in range(path.shape[1]):
            d = path[:, k, :, None]
            y = np.minimum(d + r, np.maximum(d - r, y))
        self.state = y
        return y

    def effective(
        self, commanded: np.ndarray, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Effective displacement ``[B, T]`` m felt by the backbone at ``commanded`` [B, T] m.

        ``commanded`` must be the last point the operators were driven to.
        """
        if self.state is None:
            raise ValueError("effective() before reset(): the play state is undefined")
        commanded = self._check("commanded", commanded, 2)
        d_eff = self.config.direct_weight * commanded + self.state @ self.w
        if self.config.trial_noise_std > 0:
            if rng is None:
                raise ValueError("trial_noise_std > 0 needs an rng")
            d_eff = d_eff + rng.normal(0.0, self.config.trial_noise_std, size=d_eff.shape)
        return d_eff


def straight_path(start: np.ndarray, target: np.ndarray, step: float) -> np.ndarray:
    """Commanded path from ``start`` to ``target`` (both [B, T] m) sampled every ``step`` m.

    Returns ``[B, K, T]`` with K the same for every trial (set by the longest move, measured
    as the largest single-tendon change), first sample ``start``, last sample ``target``.
    """
    start = np.asarray(start, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if start.shape != target.shape or start.ndim != 2:
        raise ValueError(f"start {start.shape} and target {target.shape} must both be [B, T]")
    if not np.isfinite(step) or step <= 0:
        raise ValueError(f"path step={step}: must be a positive length in metres")
    longest = float(np.abs(target - start).max()) if start.size else 0.0
    k = max(2, int(np.ceil(longest / step)) + 1)
    s = np.linspace(0.0, 1.0, k)[None, :, None]
    return start[:, None, :] + s * (target - start)[:, None, :]


def effective_displacements(
    config: HysteresisConfig,
    start: np.ndarray,
    target: np.ndarray,
    rng: np.random.Generator,
    step: float,
) -> np.ndarray:
    """Effective displacements ``[B, T]`` m on arrival at ``target`` after a straight move.

    ``start`` and ``target`` are ``[B, T]`` commanded displacements (m); ``step`` the path
    sampling (m). Deterministic configs return ``target`` unchanged.
    """
    target = np.asarray(target, dtype=np.float64)
    if config.deterministic:
        return target.copy()
    hyst = TendonHysteresis(config, target.shape[1])
    hyst.reset(start, rng)
    hyst.drive(straight_path(start, target, step))
    return hyst.effective(target, rng)
