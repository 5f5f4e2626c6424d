"""Figures of solved robot shapes."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from tdcr_mdn.plotting import equal_axes_3d, tidy_3d_axes


def shapes_figure(robot: Any, solution: Any, labels: Sequence[str], title: str) -> Figure:
    """3-D figure of solved backbones (lines) and their disks (circles), base frame, mm.

    Args:
        robot: the ``TendonRobot`` that solved them (disk poses and radius).
        solution: its ``RodSolution`` of B configurations.
        labels: B legend entries, one per configuration.
        title: the figure title.
    """
    positions = solution.positions.detach().cpu().numpy() * 1e3
    disk_p, disk_R = (t.detach().cpu().numpy() for t in robot.disk_poses(solution))
    disk_p = disk_p * 1e3
    phi = np.linspace(0.0, 2.0 * np.pi, 40)
    circle = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=-1)  # [40, 3]
    circle *= robot.disk_radius * 1e3

    fig = Figure(figsize=(8.0, 7.0))
    ax = fig.add_subplot(projection="3d")
    colors = matplotlib.colormaps["tab10"](np.arange(len(labels)) % 10)
    for b, label in enumerate(labels):
        ax.plot(*positions[b].T, color=colors[b], lw=2.0, label=label)
        rims = disk_p[b][:, None, :] + np.einsum("dij,cj->dci", disk_R[b], circle)
        for rim in rims:
            ax.plot(*rim.T, color=colors[b], lw=0.8, alpha=0.8)
    ax.scatter([0], [0], [0], color="k", marker="s", s=30, label="base")
    all_pts = np.concatenate([positions.reshape(-1, 3), disk_p.reshape(-1, 3)])
    equal_axes_3d(ax, all_pts, margin=robot.disk_radius * 1e3)
    tidy_3d_axes(ax, fontsize=8)
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return fig


# the demo's headline metrics (tdcr_mdn.headline): of its record (tdcr-demo's summary)
DEMO_HEADLINE = {
    "configurations": lambda r: len(r["configurations_mm"]),
    "converged": lambda r: sum(bool(c) for c in r["converged"]),
    "max_residual": lambda r: max(r["residual"]),
    "max_tension_N": lambda r: max(max(t) for t in r["tensions_N"]),
    "max_tip_distance_m": lambda r: max(
        sum((a - b) ** 2 for a, b in zip(tip, r["tip_positions_m"][0], strict=True)) ** 0.5
        for tip in r["tip_positions_m"]
    ),
}
