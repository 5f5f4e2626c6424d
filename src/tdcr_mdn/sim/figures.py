"""The seed paper's Fig. 3: one capture at a configuration beside the union of all of them."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from tdcr_mdn.data import DataSplit
from tdcr_mdn.plotting import equal_axes_3d, tidy_3d_axes


def capture_figure(split: DataSplit, index: int, trial: int = 0) -> Figure:
    """Figure: capture ``trial`` of configuration ``index`` (left), all its captures (right).

    Points in mm, base frame; the union is coloured by trial. The true backbones are drawn
    when the split stores them.
    """
    cloud = np.asarray(split.cloud(index), dtype=np.float64) * 1e3
    trials = np.asarray(split.cloud_trials(index))
    if not len(cloud):
        raise ValueError(f"configuration {index} of {split.path} has no points to draw")
    if trial not in set(trials.tolist()):
        raise ValueError(f"configuration {index} has no capture of trial {trial}")
    d_mm = ", ".join(f"{v * 1e3:.1f}" for v in split.configs[index])
    fig = Figure(figsize=(11.0, 5.5))
    cmap = matplotlib.colormaps["tab10"]
    left = fig.add_subplot(1, 2, 1, projection="3d")
    right = fig.add_subplot(1, 2, 2, projection="3d")
    one = cloud[trials == trial]
    left.scatter(*one.T, s=1.5, color=cmap(trial % 10), depthshade=False)
    left.set_title(f"one capture (trial {trial}, {len(one)} points)")
    for t in np.unique(trials):
        part = cloud[trials == t]
        right.scatter(*part.T, s=1.0, color=cmap(int(t) % 10), depthshade=False, label=f"{t}")
    right.set_title(f"all {len(np.unique(trials))} captures ({len(cloud)} points)")
    right.legend(title="trial", loc="upper left", fontsize=6, markerscale=4)
    if split.backbones is not None:
        backbones = np.asarray(split.backbones[index], dtype=np.float64) * 1e3
        left.plot(*backbones[trial].T, color="k", lw=0.8)
        for b in backbones:
            right.plot(*b.T, color="k", lw=0.5, alpha=0.6)
    for ax in (left, right):
        equal_axes_3d(ax, cloud, margin=5.0)
        tidy_3d_axes(ax, fontsize=8)
    fig.suptitle(f"{split.meta.get('source', '')} captures at d = ({d_mm}) mm")
    fig.tight_layout()
    return fig
