"""Real captures (PLY/PCD files plus a CSV) into the split format (the library of
``tdcr-import``, ``tdcr_mdn.cli.import_captures``).

The CSV has a header row. One column names the capture file (``capture``, relative to the
capture folder), an optional ``trial`` column gives the start-configuration index of the
capture, and every other column is one tendon's commanded displacement, in tendon order
(metres, or millimetres with ``units="mm"``)::

    capture,d1,d2,d3,d4,trial
    c000.ply,0.0,12.5,0.0,3.0,0
    c001.ply,0.0,12.5,0.0,3.0,1

Rows with the same displacements form one configuration (order of first appearance); its
captures' union is that configuration's cloud. Without a ``trial`` column the captures of a
configuration are numbered in row order. The captures must be in the robot base frame, or
``transform`` is a 4x4 base-from-capture matrix. Each capture can get the simulated sensor's
clean-up (``tdcr_mdn.data.cleaning``: crop, voxel down-sampling, statistical outlier removal).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d

from tdcr_mdn.data.cleaning import CLEANUP_KEYS, clean_points
from tdcr_mdn.data.split import DataSplit, load_split, write_split

UNITS = {"m": 1.0, "mm": 1e-3}
CAPTURE_COLUMN = "capture"
TRIAL_COLUMN = "trial"
SUFFIXES = (".ply", ".pcd")
Row = tuple[int, str, tuple[float, ...], int | None]  # CSV line, capture file, displacements, trial


class CaptureImportError(ValueError):
    """A row of the capture CSV (or a capture file it names) is unusable; names the row."""


def read_capture(path: str | os.PathLike[str]) -> np.ndarray:
    """Points ``[n, 3]`` float64 of a PLY/PCD file (open3d); empty or unreadable raises."""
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


def _parse_rows(csv_path: Path, scale: float) -> tuple[list[str], list[Row]]:
    """The tendon column names and the data rows of the CSV (displacements in m)."""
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


def _group_rows(rows: list[Row]) -> dict[tuple[float, ...], list[tuple[int, str, int | None]]]:
    """The rows by displacements (one configuration each, in order of first appearance):
    ``{displacements: [(CSV line, capture file, trial or None), ...]}``."""
    groups: dict[tuple[float, ...], list[tuple[int, str, int | None]]] = {}
    for line, name, displacements, trial in rows:
        groups.setdefault(displacements, []).append((line, name, trial))
    return groups


def _read_configuration(
    capture_dir: Path, csv_path: Path, captures: list[tuple[int, str, int | None]]
) -> Iterator[tuple[int, np.ndarray]]:
    """``(trial, points [n, 3])`` of each capture of one configuration, in row order; a
    capture without a trial column takes its position. A repeated trial or an unusable
    capture file raises CaptureImportError naming the row."""
    seen: dict[int, int] = {}
    for k, (line, name, trial) in enumerate(captures):
        trial = k if trial is None else trial
        if trial in seen:
            raise CaptureImportError(
                f"{csv_path.name} row {line}: trial {trial} repeats row {seen[trial]} "
                "for the same displacements"
            )
        seen[trial] = line
        try:
            yield trial, read_capture(capture_dir / name)
        except ValueError as err:
            raise CaptureImportError(f"{csv_path.name} row {line}: {err}") from None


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
            ``outlier_std_ratio`` (the keyword arguments of ``clean_points``; the sensor
            config's ``cleanup``); ``None`` keeps the points as read.
        transform: ``[4, 4]`` base-from-capture homogeneous transform (m), or ``None``.
        meta: extra JSON-able fields for ``meta.json`` (e.g. the robot config).

    Raises:
        CaptureImportError: a bad row, named by its CSV row number, or a bad capture file.
    """
    if units not in UNITS:
        raise ValueError(f"units={units!r}: allowed {sorted(UNITS)}")
    capture_dir, csv_path = Path(capture_dir), Path(csv_path)
    if transform is not None:
        transform = np.asarray(transform, dtype=np.float64)
        if transform.shape != (4, 4) or not np.isfinite(transform).all():
            raise ValueError(f"transform has shape {transform.shape}: expected a finite [4, 4]")
    if cleanup is not None:
        missing = [k for k in CLEANUP_KEYS if k not in cleanup]
        if missing:
            raise ValueError(f"cleanup lacks {missing}; needed: {list(CLEANUP_KEYS)}")
        cleanup = {k: cleanup[k] for k in CLEANUP_KEYS}
    tendons, rows = _parse_rows(csv_path, UNITS[units])

    configs, offsets, chunks, trials = [], [0], [], []
    for displacements, captures in _group_rows(rows).items():
        n_points = 0
        for trial, points in _read_configuration(capture_dir, csv_path, captures):
            if transform is not None:
                points = points @ transform[:3, :3].T + transform[:3, 3]
            if cleanup is not None:
                points = clean_points(points, **cleanup)
            chunks.append(points)
            trials.append(np.full(len(points), trial, dtype=np.int32))
            n_points += len(points)
        configs.append(displacements)
        offsets.append(offsets[-1] + n_points)
    write_split(
        out_dir,
        configs=np.asarray(configs, dtype=np.float64),
        offsets=np.asarray(offsets, dtype=np.int64),
        points=np.concatenate(chunks, axis=0),
        trial=np.concatenate(trials),
        meta={
            **dict(meta or {}),
            "source": "imported",
            "tendon_columns": tendons,
            "csv": csv_path.name,
            "units_in_csv": units,
            "cleanup": cleanup,
            "transform": None if transform is None else transform.tolist(),
        },
    )
    return load_split(out_dir)
