"""Tendon routing in the backbone's body frame.

Tendon ``i`` runs at ``r_i(s) = offset (cos theta_i(s), sin theta_i(s), 0)`` with
``theta_i(s) = angle + twist * s``: a straight tendon has ``twist = 0``; a helical one
makes ``twist * L / (2 pi)`` turns over the length ``L``. A tendon runs from the base to its
termination at arc length ``end`` (None: the tip), where it is fixed to the backbone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name}={value!r}: expected a real number")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}={value!r}: must be finite")
    return value


@dataclass(frozen=True)
class Tendon:
    """One tendon's routing.

    Attributes:
        offset: distance of the tendon from the backbone's centre line, m (> 0).
        angle: angular position at the base ``s = 0``, rad (about the body z axis from x).
        twist: rate of change of the angle along the backbone, rad/m (0 = straight).
        end: arc length of the tendon's termination, m (> 0; None: the tip). The robot
            checks it against its length.
    """

    offset: float
    angle: float = 0.0
    twist: float = 0.0
    end: float | None = None

    def __post_init__(self) -> None:
        offset = _finite("Tendon.offset", self.offset)
        if offset <= 0.0:
            raise ValueError(f"Tendon.offset={offset!r} m: must be > 0")
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "angle", _finite("Tendon.angle", self.angle))
        object.__setattr__(self, "twist", _finite("Tendon.twist", self.twist))
        if self.end is not None:
            end = _finite("Tendon.end", self.end)
            if end <= 0.0:
                raise ValueError(f"Tendon.end={end!r} m: must be > 0 (or None: the tip)")
            object.__setattr__(self, "end", end)

    @property
    def is_straight(self) -> bool:
        return self.twist == 0.0

    def end_on(self, length: float) -> float:
        """Arc length (m) of the termination on a backbone of ``length`` m."""
        return length if self.end is None else self.end

    def rest_length(self, length: float) -> float:
        """Length (m) of the tendon along the straight, unstrained backbone of ``length`` m,
        from the base to its termination."""
        return self.end_on(length) * math.hypot(1.0, self.offset * self.twist)


def segment_bounds(tendons: Sequence[Tendon], length: float) -> list[float]:
    """``[M + 1]`` m: the base, the distinct tendon ends and the tip of a backbone of
    ``length`` m, increasing (the segments are the stretches between them)."""
    return sorted({0.0, length, *(t.end_on(length) for t in tendons)})


def tendon_geometry(
    tendons: list[Tendon] | tuple[Tendon, ...], s: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Routing ``r``, ``r'`` and ``r''`` of every tendon at arc lengths ``s``.

    Args:
        tendons: ``T`` tendons.
        s: ``[G]`` arc lengths, m.

    Returns:
        ``(r [G, T, 3] m, r' [G, T, 3], r'' [G, T, 3] 1/m)`` in the body frame.
    """
    offset = torch.tensor([t.offset for t in tendons], dtype=s.dtype, device=s.device)
    angle = torch.tensor([t.angle for t in tendons], dtype=s.dtype, device=s.device)
    twist = torch.tensor([t.twist for t in tendons], dtype=s.dtype, device=s.device)
    theta = angle + twist * s[:, None]
    c, sn = torch.cos(theta), torch.sin(theta)
    zero = torch.zeros_like(theta)
    r = offset[:, None] * torch.stack((c, sn, zero), -1)
    r_p = (offset * twist)[:, None] * torch.stack((-sn, c, zero), -1)
    r_pp = (offset * twist * twist)[:, None] * torch.stack((-c, -sn, zero), -1)
    return r, r_p, r_pp
