"""A synthetic capture folder (PLY/PCD files plus their CSV) and the import command, in process."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import open3d as o3d

from tdcr_mdn.cli import import_captures as command

CONFIGS_MM = [(0.0, 10.0, 0.0, 2.5), (5.0, 0.0, 0.0, 0.0), (0.0, 0.0, 20.0, -1.0)]


def _write_cloud(path: Path, points: np.ndarray) -> None:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    assert o3d.io.write_point_cloud(str(path), pcd)


def write_capture_folder(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    """``tmp_path/captures``: 3 configurations x 2 trials of 300 points (PLY and PCD) and
    ``captures.csv`` (displacements in mm); returns the folder and the clouds by file."""
    rng = np.random.default_rng(0)
    folder = tmp_path / "captures"
    folder.mkdir()
    lines = ["capture,d1,d2,d3,d4,trial"]
    clouds = {}
    for i, config in enumerate(CONFIGS_MM):
        for trial in (1, 0):
            name = f"c{i}_{trial}.{'pcd' if trial else 'ply'}"
            z = rng.uniform(0.0, 0.2, 300)
            clouds[name] = np.stack([0.003 * np.cos(z * 90), 0.003 * np.sin(z * 90), z], axis=1)
            _write_cloud(folder / name, clouds[name])
            lines.append(",".join([name, *map(str, config), str(trial)]))
    (folder / "captures.csv").write_text("\n".join(lines) + "\n")
    return folder, clouds


def run_console_script(argv: list[str], root: Path) -> int:
    """Run the console script ``tdcr-import *argv`` in this process; its exit status."""
    argv = [*argv, f"paths.root_dir={root}"]  # Hydra's log folder
    old = sys.argv
    sys.argv = ["tdcr-import", *argv]
    try:
        command.main()
    except SystemExit as exit:
        return int(exit.code or 0)
    finally:
        sys.argv = old
    return 0
