"""Point-cloud clean-up of a capture: crop, voxel down-sampling, statistical outlier removal.

The same pipeline cleans the simulated cameras' clouds (``tdcr_mdn.sim.sensor``) and imported
real captures (``tdcr_mdn.data.importer``). Everything is in metres, robot base frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import open3d as o3d

CLEANUP_KEYS = ("crop_min", "crop_max", "voxel_size", "outlier_neighbors", "outlier_std_ratio")
"""The keyword arguments of :func:`clean_points` (fields of the sensor config)."""


def checked_cleanup(cleanup: Mapping[str, Any]) -> dict[str, Any]:
    """The keyword arguments of :func:`clean_points` from ``cleanup``, checked: ValueError
    naming ``cleanup.<key>``, the value and what is allowed."""
    missing = [k for k in CLEANUP_KEYS if k not in cleanup]
    if missing:
        raise ValueError(f"cleanup lacks {missing}; needed: {list(CLEANUP_KEYS)}")
    out = {k: cleanup[k] for k in CLEANUP_KEYS}
    try:
        box = np.asarray([out["crop_min"], out["crop_max"]], dtype=np.float64)
    except (TypeError, ValueError):
        box = np.zeros(0)
    if box.shape != (2, 3) or np.isnan(box).any() or not (box[0] < box[1]).all():
        raise ValueError(
            f"cleanup.crop_min={out['crop_min']!r}, crop_max={out['crop_max']!r}: expected "
            "two points (x, y, z) in m with crop_min < crop_max on every axis"
        )
    for key, low, kind in (("voxel_size", 0.0, float), ("outlier_neighbors", 0, int),
                           ("outlier_std_ratio", 0.0, float)):  # fmt: skip
        value = out[key]
        numeric = isinstance(value, int | float | np.number) and not isinstance(value, bool)
        whole = isinstance(value, int | np.integer)
        if not numeric or (kind is int and not whole) or not math.isfinite(value):
            raise ValueError(f"cleanup.{key}={value!r}: expected a finite {kind.__name__}")
        if value < low or (key == "outlier_std_ratio" and value == 0):
            relation = "> 0" if key == "outlier_std_ratio" else ">= 0"
            raise ValueError(f"cleanup.{key}={value!r}: must be {relation}")
    return out


def clean_points(
    points: np.ndarray,
    *,
    crop_min: Sequence[float],
    crop_max: Sequence[float],
    voxel_size: float,
    outlier_neighbors: int,
    outlier_std_ratio: float,
) -> np.ndarray:
    """The usual clean-up of a cloud ``[n, 3]`` m with open3d; returns ``[m, 3]`` float64 m.

    Crop to the box [crop_min, crop_max] m, voxel down-sampling (each occupied voxel of edge
    ``voxel_size`` m becomes the mean of its points; 0 = off), then statistical outlier
    removal (``outlier_neighbors`` neighbours, 0 = off; ``outlier_std_ratio`` std multiple).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    inside = np.all((points >= np.asarray(crop_min)) & (points <= np.asarray(crop_max)), axis=1)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[inside]))
    if voxel_size > 0 and len(pcd.points):
        pcd = pcd.voxel_down_sample(float(voxel_size))
    if outlier_neighbors > 0 and len(pcd.points) > outlier_neighbors:
        pcd, _ = pcd.remove_statistical_outlier(int(outlier_neighbors), float(outlier_std_ratio))
    return np.asarray(pcd.points, dtype=np.float64).reshape(-1, 3)
