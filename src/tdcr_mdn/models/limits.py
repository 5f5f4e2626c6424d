"""The robot's displacement limits: the box every entry to a model's input space checks.

``robot_limits`` reads them from a robot description (or any mapping with
``displacement_limits``); ``check_displacement_limits`` refuses a configuration that is
not finite or lies outside them, naming the entry, its value, the tendon's limits and a
units hint (millimetres given as metres are the usual cause). The networks' ``predict`` and
``mixture``, their fused forms, the actuation model and the planner's waypoints all use it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import Tensor

from tdcr_mdn.robot.config import robot_config

# m: how far past the robot's displacement limits an input may lie (rounding of the limits)
LIMIT_TOLERANCE = 1e-9


def _short(x: float) -> float:
    """``x`` to 6 significant digits, for messages (``10.0``, ``-0.01``)."""
    return float(f"{x:.6g}")


def robot_limits(config: Any, n_tendons: int) -> tuple[Tensor, Tensor] | None:
    """``(low [T], high [T])`` float64 displacement limits, m, of the robot ``config``
    describes: a full robot description (``tdcr_mdn.robot.config.robot_config``) or any
    mapping with ``displacement_limits`` (a pair or ``T`` pairs); None when it names no
    limits (toy data). ValueError when the robot has another tendon count."""
    if config is None:
        return None
    try:
        robot = robot_config(config)
    except (ValueError, TypeError):
        robot = None
    if robot is not None:
        limits = np.asarray(robot.displacement_limits, dtype=np.float64)
    elif isinstance(config, Mapping) and config.get("displacement_limits") is not None:
        try:
            limits = np.asarray(config["displacement_limits"], dtype=np.float64)
        except (TypeError, ValueError):
            limits = np.empty(0)
        if limits.shape == (2,):
            limits = np.stack([limits] * n_tendons)
        if (
            limits.ndim != 2
            or limits.shape[1] != 2
            or not np.isfinite(limits).all()
            or not (limits[:, 0] < limits[:, 1]).all()
        ):
            raise ValueError(
                f"robot_config.displacement_limits={config['displacement_limits']!r}: expected "
                f"finite (low, high) m with low < high, or {n_tendons} such pairs"
            )
    else:
        return None
    if len(limits) != n_tendons:
        raise ValueError(
            f"robot_config: the robot has {len(limits)} tendons but n_tendons={n_tendons}"
        )
    return torch.from_numpy(limits[:, 0].copy()), torch.from_numpy(limits[:, 1].copy())


def check_displacement_limits(
    d: Tensor | np.ndarray,
    limits: tuple[Tensor, Tensor] | tuple[np.ndarray, np.ndarray] | None,
    name: str = "tendon_displacements",
) -> None:
    """ValueError unless every row of ``d [B, T]`` m (torch or numpy) is finite and (when
    ``limits`` are known) within them, to :data:`LIMIT_TOLERANCE` plus the rounding of
    ``d``'s dtype. The message names the entry, its value, the tendon's limits and a units
    hint."""
    if isinstance(d, np.ndarray):
        d = torch.from_numpy(d)
    if limits is not None:
        limits = tuple(torch.as_tensor(np.asarray(v, dtype=np.float64)) for v in limits)
    finite = torch.isfinite(d).all(dim=1)
    if not bool(finite.all()):
        bad = int((~finite).nonzero()[0, 0])
        raise ValueError(
            f"{name}: row {bad} is not finite ({d[bad].tolist()}); "
            "displacements must be finite numbers in metres"
        )
    if limits is None:
        return
    x = d.detach().double()
    lo, hi = (v.to(x.device) for v in limits)
    eps = torch.finfo(d.dtype).eps if torch.is_floating_point(d) else 0.0
    tol = LIMIT_TOLERANCE + 2 * eps * torch.maximum(lo.abs(), hi.abs())
    out = (x < lo - tol) | (x > hi + tol)
    if not bool(out.any()):
        return
    b, j = (int(v) for v in out.nonzero()[0])
    value, low, high = float(x[b, j]), float(lo[j]), float(hi[j])
    if low - float(tol[j]) <= value / 1000 <= high + float(tol[j]):
        hint = "values in mm? divide by 1000"
    else:
        hint = "the model is defined inside the robot's displacement box only"
    raise ValueError(
        f"{name}[{b}, {j}]: {_short(value)!r} m is outside tendon {j}'s limits "
        f"[{_short(low)!r}, {_short(high)!r}] m: {hint}"
    )
