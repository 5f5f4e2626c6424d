"""Point-cloud clean-up of a capture: crop, voxel down-sampling, statistical outlier removal.

The same pipeline cleans the simulated cameras' clouds (``tdcr_mdn.sim.sensor``) and imported
real captures (``tdcr_mdn.data.importer``). Everything is in metres, robot base frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import open3d as o3d

CLEANUP_KEYS = ("crop_min", "crop_max", "voxel_size", "outlier_neighbors", "outlier_std_ratio")
"""The keyword arguments of :func:`clean_points` (fields of the sensor config)."""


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
