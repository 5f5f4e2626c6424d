"""``tdcr-import``: real captures (PLY/PCD files plus a CSV) into the split format.

The CSV has a header row. One column names the capture file (``capture``, relative to the
capture folder), an optional ``trial`` column gives the start-configuration index of the
capture, and every other column is one tendon's commanded displacement, in tendon order
(metres, or millimetres with ``--units mm``)::

    capture,d1,d2,d3,d4,trial
    c000.ply,0.0,12.5,0.0,3.0,0
    c001.ply,0.0,12.5,0.0,3.0,1

Rows with the same displacements form one configuration (order of first appearance); its
captures' union is that configuration's cloud. Without a ``trial`` column the captures of a
configuration are numbered in row order. The captures must be in the robot base frame, or
``--transform`` gives a 4x4 base-from-capture matrix (text file). Each capture gets the
simulated sensor's clean-up (crop, voxel down-sampling, statistical outlier removal), with
the settings of ``--sensor-config`` (default ``conf/sensor/d405_pair.yaml``).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tdcr_mdn.cli import CONF_DIR
from tdcr_mdn.data.split import DataSplit, load_split, write_split

UNITS = {"m": 1.0, "mm": 1e-3}
CAPTURE_COLUMN = "capture"
TRIAL_COLUMN = "trial"
SUFFIXES = (".ply", ".pcd")
CLEANUP_KEYS = ("crop_min", "crop_max", "voxel_size", "outlier_neighbors", "outlier_std_ratio")
DEFAULT_SENSOR_CONFIG = CONF_DIR / "sensor" / "d405_pair.yaml"


class CaptureImportError(ValueError):
    """A row of the capture CSV (or a capture file it names) is unusable; names the row."""


def read_capture(path: str | os.PathLike[str]) -> np.ndarray:
    """Points ``[n, 3]`` float64 of a PLY/PCD file (open3d); empty or unreadable raises."""
    import open3d as o3d

    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise ValueError(f"{path.name}: unsupported capture type, allowed {SUFFIXES}")
    if not path.is_file():
        raise ValueError(f"capture file '{path.name}' not found")
    points = np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=np.float64)
    if points.size == 0:
        raise ValueError(f"capture file '{path.name}' holds no readable points")
    if not np.isfinite(points).all():
        points = points[np.isfinite(points).all(axis=1)]
        if not len(points):
            raise ValueError(f"capture file '{path.name}' holds only NaN/inf points")
    return points


def _parse_rows(
    csv_path: Path, scale: float
) -> tuple[list[str], list[tuple[int, str, tuple[float, ...], int | None]]]:
    with open(csv_path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise CaptureImportError(f"{csv_path.name}: empty file, expected a header row")
    header = [h.strip() for h in rows[0]]
    if CAPTURE_COLUMN not in header:
        raise CaptureImportError(
            f"{csv_path.name} row 1: header {header} lacks the '{CAPTURE_COLUMN}' column"
        )
    if len(set(header)) != len(header):
        raise CaptureImportError(f"{csv_path.name} row 1: duplicate column names in {header}")
    tendons = [h for h in header if h not in (CAPTURE_COLUMN, TRIAL_COLUMN)]
    if not tendons:
        raise CaptureImportError(f"{csv_path.name} row 1: no tendon displacement columns")
    parsed = []
    for line, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        where = f"{csv_path.name} row {line}"
        if len(row) != len(header):
            raise CaptureImportError(f"{where}: {len(row)} fields, the header has {len(header)}")
        cells = dict(zip(header, (c.strip() for c in row), strict=True))
        displacements = []
        for name in tendons:
            try:
                value = float(cells[name])
            except ValueError:
                raise CaptureImportError(
                    f"{where}: column '{name}' = {cells[name]!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise CaptureImportError(
                    f"{where}: column '{name}' = {cells[name]!r} is not finite"
                )
            displacements.append(value * scale)
        trial = None
        if TRIAL_COLUMN in cells:
            text = cells[TRIAL_COLUMN]
            if not text.isdigit():
                raise CaptureImportError(
                    f"{where}: column '{TRIAL_COLUMN}' = {text!r}, expected an integer >= 0"
                )
            trial = int(text)
        if not cells[CAPTURE_COLUMN]:
            raise CaptureImportError(f"{where}: column '{CAPTURE_COLUMN}' is empty")
        parsed.append((line, cells[CAPTURE_COLUMN], tuple(displacements), trial))
    if not parsed:
        raise CaptureImportError(f"{csv_path.name}: no data rows after the header")
    return tendons, parsed


def import_captures(
    capture_dir: str | os.PathLike[str],
    csv_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    units: str = "m",
    cleanup: Mapping[str, Any] | None = None,
    transform: np.ndarray | None = None,
    meta: Mapping[str, Any] | None = None,
) -> DataSplit:
    """Import a capture folder and its CSV into the split folder ``out_dir``; return it loaded.

    Args:
        capture_dir: folder holding the PLY/PCD files named in the CSV.
        csv_path: the CSV (see the module docstring).
        out_dir: split folder to write (replaced if present).
        units: unit of the displacement columns, ``m`` or ``mm``.
        cleanup: ``crop_min``, ``crop_max`` (m), ``voxel_size`` (m), ``outlier_neighbors``,
            ``outlier_std_ratio`` as in ``SensorConfig``; ``None`` keeps the points as read.
        transform: ``[4, 4]`` base-from-capture homogeneous transform (m), or ``None``.
        meta: extra JSON-able fields for ``meta.json`` (e.g. the robot config).

    Raises:
        CaptureImportError: a bad row, named by its CSV row number, or a bad capture file.
    """
    from tdcr_mdn.sim.sensor import clean_points

    if units not in UNITS:
        raise ValueError(f"units={units!r}: allowed {sorted(UNITS)}")
    capture_dir, csv_path = Path(capture_dir), Path(csv_path)
    if transform is not None:
        transform = np.asarray(transform, dtype=np.float64)
        if transform.shape != (4, 4) or not np.isfinite(transform).all():
            raise ValueError(f"transform has shape {transform.shape}: expected a finite [4, 4]")
    if cleanup is not None:
        cleanup = {k: cleanup[k] for k in CLEANUP_KEYS}
    tendons, rows = _parse_rows(csv_path, UNITS[units])

    groups: dict[tuple[float, ...], list[tuple[int, str, int | None]]] = {}
    for line, name, displacements, trial in rows:
        groups.setdefault(displacements, []).append((line, name, trial))
    configs, offsets, chunks, trials = [], [0], [], []
    for displacements, captures in groups.items():
        seen: dict[int, int] = {}
        n_points = 0
        for k, (line, name, trial) in enumerate(captures):
            trial = k if trial is None else trial
            if trial in seen:
                raise CaptureImportError(
                    f"{csv_path.name} row {line}: trial {trial} repeats row {seen[trial]} "
                    "for the same displacements"
                )
            seen[trial] = line
            try:
                points = read_capture(capture_dir / name)
            except ValueError as err:
                raise CaptureImportError(f"{csv_path.name} row {line}: {err}") from None
            if transform is not None:
                points = points @ transform[:3, :3].T + transform[:3, 3]
            if cleanup is not None:
                points = clean_points(points, **cleanup)
            chunks.append(points)
            trials.append(np.full(len(points), trial, dtype=np.int32))
            n_points += len(points)
        configs.append(displacements)
        offsets.append(offsets[-1] + n_points)
    full_meta = {
        **dict(meta or {}),
        "source": "imported",
        "tendon_columns": tendons,
        "csv": csv_path.name,
        "units_in_csv": units,
        "cleanup": cleanup,
        "transform": None if transform is None else transform.tolist(),
    }
    write_split(
        out_dir,
        configs=np.asarray(configs, dtype=np.float64),
        offsets=np.asarray(offsets, dtype=np.int64),
        points=np.concatenate(chunks, axis=0),
        trial=np.concatenate(trials),
        meta=full_meta,
    )
    return load_split(out_dir)


def _cleanup_from_yaml(path: Path) -> dict[str, Any]:
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    missing = [k for k in CLEANUP_KEYS if k not in cfg]
    if missing:
        raise ValueError(f"{path.name}: sensor config lacks clean-up keys {missing}")
    return {k: cfg[k] for k in CLEANUP_KEYS}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``tdcr-import CAPTURE_DIR CSV OUT_DIR [--units mm] [...]``."""
    parser = argparse.ArgumentParser(
        prog="tdcr-import",
        description="Import PLY/PCD captures plus a CSV of tendon displacements as a data split.",
    )
    parser.add_argument("capture_dir", type=Path, help="folder of PLY/PCD captures")
    parser.add_argument("csv", type=Path, help="CSV: capture, one column per tendon, [trial]")
    parser.add_argument("out_dir", type=Path, help="split folder to write (e.g. data/lab/train)")
    parser.add_argument("--units", choices=sorted(UNITS), default="m", help="displacement unit")
    parser.add_argument(
        "--sensor-config",
        type=Path,
        default=DEFAULT_SENSOR_CONFIG,
        help="sensor YAML whose crop/voxel/outlier settings clean each capture",
    )
    parser.add_argument("--no-clean", action="store_true", help="keep the points as read")
    parser.add_argument("--transform", type=Path, help="text file with a 4x4 base-from-capture")
    args = parser.parse_args(argv)
    try:
        cleanup = None if args.no_clean else _cleanup_from_yaml(args.sensor_config)
        transform = None if args.transform is None else np.loadtxt(args.transform)
        split = import_captures(
            args.capture_dir,
            args.csv,
            args.out_dir,
            units=args.units,
            cleanup=cleanup,
            transform=transform,
        )
    except (ValueError, OSError) as err:
        print(f"tdcr-import: error: {err}", file=sys.stderr)
        return 2
    print(
        f"tdcr-import: wrote {split.path} ({split.n_configs} configurations, "
        f"{split.n_points} points, {split.n_tendons} tendons)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
