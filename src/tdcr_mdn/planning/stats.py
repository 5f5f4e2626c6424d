"""Binomial estimates with exact intervals: a collision rate, a Monte Carlo probability.

Every rate the planning stage reports (a simulated robot's collision rate over rollouts, a
model's collision probability over samples, a pooled Monte Carlo check) is ``k`` events
in ``n`` trials with a Clopper-Pearson interval: exact, conservative, never outside
[0, 1], and meaningful at ``k = 0``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.stats import binomtest


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact two-sided ``confidence`` interval of a binomial probability from ``k`` of ``n``.

    ``n = 0`` (nothing observed) gives ``(0, 1)``.
    """
    k, n = int(k), int(n)
    if n < 0 or not 0 <= k <= max(n, 0):
        raise ValueError(f"k={k}, n={n}: need 0 <= k <= n")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence={confidence}: must be in (0, 1)")
    if n == 0:
        return 0.0, 1.0
    interval = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return float(interval.low), float(interval.high)


@dataclass(frozen=True)
class RateEstimate:
    """``k`` events in ``n`` trials: the rate ``p = k / n`` and its exact interval.

    Attributes:
        p: the estimate (NaN when ``n = 0``).
        lower, upper: the Clopper-Pearson ``confidence`` interval.
        n: trials counted (e.g. rollouts whose every rod solve converged).
        k: events among them (e.g. rollouts that collided).
        n_unconverged: trials left out because they could not be evaluated (never
            counted as event-free).
        confidence: the interval's level.
        members: the estimates of the members of an ensemble (empty for one estimate).
    """

    p: float
    lower: float
    upper: float
    n: int
    k: int
    n_unconverged: int = 0
    confidence: float = 0.95
    members: tuple[float, ...] = ()

    @classmethod
    def from_counts(
        cls, k: int, n: int, *, n_unconverged: int = 0, confidence: float = 0.95
    ) -> RateEstimate:
        lower, upper = clopper_pearson(k, n, confidence)
        p = k / n if n > 0 else float("nan")
        return cls(p, lower, upper, int(n), int(k), int(n_unconverged), float(confidence))

    @classmethod
    def from_members(
        cls,
        ks: Sequence[int],
        n: int,
        *,
        n_unconverged: int = 0,
        confidence: float = 0.95,
        shifted: Sequence[int] = (),
        n_shifted: int | None = None,
    ) -> RateEstimate:
        """Several estimators' ``k_m`` of ``n`` each (an ensemble on the same samples): ``p``
        their mean, the interval from the lowest lower to the highest upper limit, so it
        holds the estimators' disagreement as well as each one's sampling error; ``k`` is
        the members' mean count rounded to an integer (``p`` is the exact mean).
        ``shifted``: counts of ``n_shifted`` (None: ``n``) under draws of the model's error,
        whose limits the interval also spans (they do not enter ``p``)."""
        ks = [int(k) for k in np.asarray(ks).reshape(-1)]
        if len(ks) == 0:
            raise ValueError("from_members: no estimates")
        drawn = [int(k) for k in np.asarray(shifted, dtype=np.int64).reshape(-1)]
        m = n if n_shifted is None else int(n_shifted)
        limits = [clopper_pearson(k, n, confidence) for k in ks]
        limits += [clopper_pearson(k, m, confidence) for k in drawn]
        p = float(np.mean(ks)) / n if n > 0 else float("nan")
        return cls(
            p,
            min(lo for lo, _ in limits),
            max(hi for _, hi in limits),
            int(n),
            round(float(np.mean(ks))),
            int(n_unconverged),
            float(confidence),
            tuple(k / n if n > 0 else float("nan") for k in ks),
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
