"""Small matplotlib helpers shared by the figures of every stage, and the manifest a
figure writer keeps of the files it wrote (:func:`replace_figures`), so the figures of
removed jobs and tasks go away without touching anything else."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.ticker import MaxNLocator

from tdcr_mdn.io import atomic_write_json


def equal_axes_3d(
    ax: Any, points: np.ndarray, margin: float = 0.0, unit: str | None = "mm"
) -> None:
    """Give a 3-D axes one scale on x, y and z: a cube around ``points`` ``[N, 3]``.

    The cube's half-width is half the largest extent of the points plus ``margin`` (same
    units as the points); ``unit`` labels the axes ("x [mm]"), ``None`` leaves the labels.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) + margin
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    if unit is not None:
        ax.set_xlabel(f"x [{unit}]")
        ax.set_ylabel(f"y [{unit}]")
        ax.set_zlabel(f"z [{unit}]")


def tidy_3d_axes(ax: Any, unit: str = "mm", *, zoom: float = 0.85, fontsize: float = 7) -> None:
    """Room for a 3-D axes' labels: the cube drawn a little smaller than its box (``zoom``),
    at most four ticks an axis and none at its ends (where two axes' labels meet), small
    tick labels, the axes labelled ``x [unit]``. Call after the limits are set."""
    ax.set_box_aspect((1, 1, 1), zoom=zoom)
    for axis, name, pad in ((ax.xaxis, "x", 3), (ax.yaxis, "y", 6), (ax.zaxis, "z", 4)):
        axis.set_major_locator(MaxNLocator(nbins=4, prune="both"))
        axis.set_label_text(f"{name} [{unit}]", fontsize=fontsize)
        axis.labelpad = pad
    ax.tick_params(labelsize=fontsize - 1, pad=0)


def figure_manifest(folder: str | os.PathLike[str], writer: str) -> Path:
    """The manifest of what ``writer`` wrote in ``folder``: ``<folder>/.<writer>.figures.json``."""
    if not writer or any(c in writer for c in "/\\") or writer.startswith("."):
        raise ValueError(
            f"writer={writer!r}: must be a non-empty name without path separators that does "
            "not start with '.'"
        )
    return Path(folder) / f".{writer}.figures.json"


def replace_figures(
    folder: str | os.PathLike[str], writer: str, files: Iterable[str | os.PathLike[str]]
) -> list[Path]:
    """Record ``files`` (inside ``folder``) as what ``writer`` has written there now, and
    delete the files its previous manifest lists that are not among them.

    Only files of the writer's own manifest are ever deleted: files other writers or
    people put in ``folder`` stay, and so does everything when there is no manifest yet.
    Returns the deleted files.
    """
    root = Path(folder).resolve()
    manifest = figure_manifest(folder, writer)
    names = set()
    for file in files:
        path = Path(file).resolve()
        if not path.is_relative_to(root):
            raise ValueError(f"files: {file} is not inside the writer's folder {root}")
        names.add(path.relative_to(root).as_posix())
    previous: list[str] = []
    if manifest.is_file():
        try:
            previous = list(json.loads(manifest.read_text(encoding="utf-8"))["files"])
        except (ValueError, KeyError, TypeError):
            previous = []  # an unreadable manifest deletes nothing
    removed = []
    for name in sorted(set(previous) - names):
        path = (root / name).resolve()
        if path.is_relative_to(root) and path.is_file():
            path.unlink()
            removed.append(path)
    atomic_write_json(manifest, {"writer": writer, "files": sorted(names)})
    return removed
