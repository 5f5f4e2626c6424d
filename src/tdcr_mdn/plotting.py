"""Small matplotlib helpers shared by the figures of every stage."""

from __future__ import annotations

from typing import Any

import numpy as np


def equal_axes_3d(
    ax: Any, points: np.ndarray, margin: float = 0.0, unit: str | None = "mm"
) -> None:
    """Give a 3-D axes one scale on x, y and z: a cube around ``points`` ``[N, 3]``.

    The cube's half-width is half the largest extent of the points plus ``margin`` (same
    units as the points); ``unit`` labels the axes ("x (mm)"), ``None`` leaves the labels.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) + margin
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    if unit is not None:
        ax.set_xlabel(f"x ({unit})")
        ax.set_ylabel(f"y ({unit})")
        ax.set_zlabel(f"z ({unit})")
