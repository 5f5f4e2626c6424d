"""On-disk point-cloud data set: one folder per split, memory-mapped and validated.

Layout of a split folder::

    configs.npy    float32 [N, T]        commanded tendon displacements (m, positive = pulled)
    offsets.npy    int64   [N+1]         points of configuration n are rows offsets[n]:offsets[n+1]
    points.npy     float32 [P, 3]        measured points, robot-base frame (m)
    trial.npy      int32   [P]           start-configuration (trial) index of each point
    backbones.npy  float32 [N, M, S, 3]  optional: true backbone of trial m of configuration n (m)
    starts.npy     float32 [N, M, T]     optional: commanded start of trial m's approach move (m)
    meta.json      format_version, source, robot/sensor/uncertainty configs, seed, counts,
                   arrays: {name: {sha256, shape, dtype}}

The same inputs give the same bytes (``np.save`` is deterministic, ``meta.json`` is written
with sorted keys and holds no timestamps), so content hashes (DVC, MLflow tags) are stable.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tdcr_mdn.io import atomic_save_npy, atomic_write_json, sha256_file

FORMAT_VERSION = 1
"""Version of the split layout; bumped whenever a file, dtype or meta field changes meaning."""

SOURCES = ("simulated", "imported")
META_FILE = "meta.json"
_DTYPES = {
    "configs": np.dtype(np.float32),
    "offsets": np.dtype(np.int64),
    "points": np.dtype(np.float32),
    "trial": np.dtype(np.int32),
    "backbones": np.dtype(np.float32),
    "starts": np.dtype(np.float32),
}
_OPTIONAL = ("backbones", "starts")
_REQUIRED = ("configs", "offsets", "points", "trial")
_DERIVED_META = ("format_version", "counts", "arrays")
_FINITE_CHUNK = 1 << 22  # rows per chunk when scanning a memory-mapped array for NaN/inf


class DataFormatError(ValueError):
    """A split folder (or the arrays handed to ``write_split``) breaks the format.

    The message names the file and what is wrong with it.
    """


class DataSplit:
    """A validated, memory-mapped split (see the module docstring for the layout).

    Attributes:
        path: the split folder.
        configs: ``[N, T]`` float32 commanded tendon displacements (m).
        offsets: ``[N+1]`` int64 row offsets into ``points`` per configuration.
        points: ``[P, 3]`` float32 points in the robot-base frame (m).
        trial: ``[P]`` int32 start-configuration index of each point.
        backbones: ``[N, M, S, 3]`` float32 true backbones (m), or ``None``.
        starts: ``[N, M, T]`` float32 commanded start of each trial's approach (m), or
            ``None`` (the motion that led to a capture is what its hysteresis depends on).
        meta: the parsed ``meta.json``.
    """

    def __init__(
        self,
        path: Path,
        *,
        configs: np.ndarray,
        offsets: np.ndarray,
        points: np.ndarray,
        trial: np.ndarray,
        backbones: np.ndarray | None,
        meta: dict[str, Any],
        starts: np.ndarray | None = None,
    ) -> None:
        self.path = path
        self.configs = configs
        self.offsets = offsets
        self.points = points
        self.trial = trial
        self.backbones = backbones
        self.starts = starts
        self.meta = meta

    @property
    def n_configs(self) -> int:
        """Number of configurations N."""
        return int(self.configs.shape[0])

    @property
    def n_tendons(self) -> int:
        """Number of tendons T."""
        return int(self.configs.shape[1])

    @property
    def n_points(self) -> int:
        """Total number of points P."""
        return int(self.points.shape[0])

    @property
    def n_trials(self) -> int:
        """Trial ids lie in ``[0, n_trials)`` (start configurations per configuration)."""
        return int(self.meta["counts"]["n_trials"])

    def __len__(self) -> int:
        return self.n_configs

    def _rows(self, i: int) -> slice:
        if not isinstance(i, int | np.integer) or isinstance(i, bool):
            raise TypeError(f"configuration index must be an int, got {type(i).__name__}")
        if not -self.n_configs <= i < self.n_configs:
            raise IndexError(f"configuration index {i} out of range for {self.n_configs} configs")
        i = int(i) % self.n_configs
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def cloud(self, i: int) -> np.ndarray:
        """Union of all captures of configuration ``i``: ``[n_i, 3]`` float32, metres."""
        return self.points[self._rows(i)]

    def cloud_trials(self, i: int) -> np.ndarray:
        """Trial index of each point of ``cloud(i)``: ``[n_i]`` int32."""
        return self.trial[self._rows(i)]

    def __repr__(self) -> str:
        return (
            f"DataSplit({str(self.path)!r}, n_configs={self.n_configs}, "
            f"n_tendons={self.n_tendons}, n_points={self.n_points}, "
            f"source={self.meta.get('source')!r})"
        )


def dataset_sha256(*splits: DataSplit) -> str:
    """sha256 (hex) over the splits' ``meta.json`` files, which hold the sha256 of every
    array: one content hash of a data set (MLflow tags, summaries)."""
    h = hashlib.sha256()
    for split in splits:
        h.update((Path(split.path) / META_FILE).read_bytes())
    return h.hexdigest()


def _jsonable(obj: Any, where: str = "meta") -> Any:
    """Plain JSON types from numpy scalars/arrays, tuples and mappings (keys made str)."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist(), where)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        raise ValueError(f"{where}={obj!r}: meta values must be finite numbers")
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    raise TypeError(f"{where} has type {type(obj).__name__}: meta must be JSON-serialisable")


def _all_finite(array: np.ndarray) -> bool:
    flat = array.reshape(array.shape[0], -1) if array.ndim > 1 else array.reshape(-1, 1)
    return all(
        bool(np.isfinite(flat[s : s + _FINITE_CHUNK]).all())
        for s in range(0, flat.shape[0], _FINITE_CHUNK)
    )


def _check_arrays(arrays: dict[str, np.ndarray], n_trials: int | None, where: str) -> int:
    """Check shapes, dtypes, values and cross-array consistency; return n_trials.

    ``where`` (the split folder) prefixes the file names in messages. Raises DataFormatError.
    """

    def fail(name: str, problem: str) -> None:
        raise DataFormatError(f"{where}/{name}.npy: {problem}")

    for name, array in arrays.items():
        if array.dtype != _DTYPES[name]:
            fail(name, f"dtype {array.dtype}, expected {_DTYPES[name]}")
    configs, offsets, points, trial = (arrays[n] for n in _REQUIRED)
    if configs.ndim != 2 or configs.shape[1] < 1:
        fail("configs", f"shape {configs.shape}, expected [N, T] with T >= 1")
    n = configs.shape[0]
    if offsets.shape != (n + 1,):
        fail("offsets", f"shape {offsets.shape}, expected [N+1] = ({n + 1},) for N = {n} configs")
    if points.ndim != 2 or points.shape[1] != 3:
        fail("points", f"shape {points.shape}, expected [P, 3]")
    p = points.shape[0]
    if trial.shape != (p,):
        fail("trial", f"shape {trial.shape}, expected [P] = ({p},) to match points.npy")
    if not _all_finite(configs):
        fail("configs", "contains NaN or infinite values")
    if not _all_finite(points):
        fail("points", "contains NaN or infinite values")
    if int(offsets[0]) != 0:
        fail("offsets", f"offsets[0] = {int(offsets[0])}, expected 0")
    if int(offsets[-1]) != p:
        fail("offsets", f"offsets[-1] = {int(offsets[-1])}, expected P = {p} (rows of points.npy)")
    steps = np.diff(offsets)
    if (steps < 0).any():
        k = int(np.argmax(steps < 0))
        fail(
            "offsets", f"not monotone: offsets[{k + 1}] = {int(offsets[k + 1])} < {int(offsets[k])}"
        )
    backbones = arrays.get("backbones")
    if backbones is not None:
        if backbones.ndim != 4 or backbones.shape[0] != n or backbones.shape[3] != 3:
            fail("backbones", f"shape {backbones.shape}, expected [N, M, S, 3] with N = {n}")
        if not _all_finite(backbones):
            fail("backbones", "contains NaN or infinite values")
        if n_trials is None:
            n_trials = int(backbones.shape[1])
        elif backbones.shape[1] != n_trials:
            fail("backbones", f"has M = {backbones.shape[1]} trials, counts say {n_trials}")
    starts = arrays.get("starts")
    if starts is not None:
        if starts.ndim != 3 or starts.shape[0] != n or starts.shape[2] != configs.shape[1]:
            fail(
                "starts", f"shape {starts.shape}, expected [N, M, T] = [{n}, M, {configs.shape[1]}]"
            )
        if not _all_finite(starts):
            fail("starts", "contains NaN or infinite values")
        if n_trials is None:
            n_trials = int(starts.shape[1])
        elif starts.shape[1] != n_trials:
            fail("starts", f"has M = {starts.shape[1]} trials, counts say {n_trials}")
    if n_trials is None:
        n_trials = int(trial.max()) + 1 if p else 0
    if p:
        lo, hi = int(trial.min()), int(trial.max())
        if lo < 0 or hi >= n_trials:
            fail("trial", f"trial ids span [{lo}, {hi}], allowed [0, {n_trials - 1}]")
    return n_trials


def _typed_arrays(**arrays: np.ndarray | None) -> dict[str, np.ndarray]:
    """The given arrays (None left out) as contiguous arrays of the format's dtypes.

    Raises:
        DataFormatError: an integer array holds non-integers, or a real one non-numbers.
    """
    out: dict[str, np.ndarray] = {}
    for name, value in arrays.items():
        if value is None:
            continue
        value = np.asarray(value)
        kind = _DTYPES[name].kind
        if kind == "i" and value.dtype.kind not in "iu":
            raise DataFormatError(f"{name}: dtype {value.dtype}, expected integers")
        if kind == "f" and value.dtype.kind not in "fiu":
            raise DataFormatError(f"{name}: dtype {value.dtype}, expected real numbers")
        out[name] = np.ascontiguousarray(value.astype(_DTYPES[name], copy=False))
    return out


def _split_meta(
    meta: Mapping[str, Any], given_counts: Any, arrays: Mapping[str, np.ndarray], n_trials: int
) -> dict[str, Any]:
    """``meta.json`` without ``arrays``: the given fields (JSON-checked), the format version
    and the counts (the given extra ones plus those of the arrays)."""
    full_meta = {k: v for k, v in _jsonable(dict(meta)).items() if k not in _DERIVED_META}
    extra_counts = {k: v for k, v in _jsonable(given_counts).items() if k != "n_trials"}
    full_meta["format_version"] = FORMAT_VERSION
    full_meta["counts"] = {
        **extra_counts,
        "n_configs": int(arrays["configs"].shape[0]),
        "n_tendons": int(arrays["configs"].shape[1]),
        "n_points": int(arrays["points"].shape[0]),
        "n_trials": int(n_trials),
    }
    return full_meta


def write_split(
    path: str | os.PathLike[str],
    *,
    configs: np.ndarray,
    offsets: np.ndarray,
    points: np.ndarray,
    trial: np.ndarray,
    meta: Mapping[str, Any],
    backbones: np.ndarray | None = None,
    starts: np.ndarray | None = None,
) -> None:
    """Write a split folder atomically (temporary folder beside ``path``, fsync, rename).

    Args:
        path: the split folder to create (replaced if it exists).
        configs: ``[N, T]`` commanded tendon displacements (m); stored as float32.
        offsets: ``[N+1]`` row offsets, 0 .. P, non-decreasing; stored as int64.
        points: ``[P, 3]`` points in the robot-base frame (m); stored as float32.
        trial: ``[P]`` trial index of each point; stored as int32.
        meta: ``source`` ("simulated" or "imported") plus free JSON-able fields (robot,
            sensor, uncertainty, seed, ...). ``format_version``, ``counts`` and ``arrays``
            are computed here and overwrite any given values; ``counts.n_trials`` may be
            given (otherwise it is M of ``backbones``, else of ``starts``, else
            ``max(trial) + 1``).
        backbones: optional ``[N, M, S, 3]`` true backbones (m); stored as float32.
        starts: optional ``[N, M, T]`` commanded start of each trial's approach move (m);
            stored as float32.

    Raises:
        DataFormatError: the arrays are inconsistent (the message names the array).
        ValueError / TypeError: ``meta`` lacks a valid ``source`` or is not JSON-able.
    """
    path = Path(path)
    source = meta.get("source")
    if source not in SOURCES:
        raise ValueError(f"meta['source']={source!r}: allowed are {SOURCES}")
    given_counts = meta.get("counts") or {}
    n_trials = given_counts.get("n_trials") if isinstance(given_counts, Mapping) else None
    arrays = _typed_arrays(
        configs=configs,
        offsets=offsets,
        points=points,
        trial=trial,
        backbones=backbones,
        starts=starts,
    )
    n_trials = _check_arrays(arrays, None if n_trials is None else int(n_trials), str(path))
    full_meta = _split_meta(meta, given_counts, arrays, n_trials)

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        full_meta["arrays"] = {
            name: {
                "sha256": atomic_save_npy(tmp / f"{name}.npy", array),
                "shape": list(array.shape),
                "dtype": array.dtype.str,
            }
            for name, array in arrays.items()
        }
        atomic_write_json(tmp / META_FILE, full_meta)
        os.chmod(tmp, 0o755)  # mkdtemp makes 0o700
        _replace_dir(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _replace_dir(tmp: Path, path: Path) -> None:
    """Rename the finished folder ``tmp`` onto ``path``.

    A folder cannot be renamed over a non-empty one, so an existing ``path`` is first moved
    aside; a reader therefore sees the old split, nothing, or the new split, never a mix.
    """
    _fsync_dir(tmp)
    old = None
    if path.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
        os.replace(path, old / path.name)
    os.replace(tmp, path)
    _fsync_dir(path.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _load_array(path: Path, name: str, meta: dict[str, Any], verify_hash: bool) -> np.ndarray:
    file = path / f"{name}.npy"
    record = meta["arrays"].get(name)
    if not isinstance(record, Mapping) or not {"sha256", "shape", "dtype"} <= set(record):
        raise DataFormatError(
            f"{path / META_FILE}: arrays.{name} missing or lacks sha256/shape/dtype"
        )
    if not file.is_file():
        raise DataFormatError(f"{file}: file missing (meta.json lists it)")
    try:
        array = np.load(file, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        raise DataFormatError(
            f"{file}: not a readable .npy array (truncated or corrupted: {err})"
        ) from err
    if list(array.shape) != list(record["shape"]):
        raise DataFormatError(
            f"{file}: shape {list(array.shape)} differs from meta.json {record['shape']}"
        )
    if array.dtype.str != record["dtype"]:
        raise DataFormatError(
            f"{file}: dtype {array.dtype.str} differs from meta.json {record['dtype']}"
        )
    if verify_hash:
        digest = sha256_file(file)
        if digest != record["sha256"]:
            raise DataFormatError(
                f"{file}: sha256 {digest[:12]}... differs from meta.json "
                f"{str(record['sha256'])[:12]}... (file changed or corrupted since written)"
            )
    return array


def load_split(path: str | os.PathLike[str], verify_hashes: bool = True) -> DataSplit:
    """Open a split folder: memory-mapped arrays, validated against ``meta.json``.

    Checks format version, presence, shape and dtype of every array (against the format and
    against ``meta.json``), finite values, offsets (start 0, non-decreasing, end P), trial ids
    in ``[0, n_trials)``, counts, and (``verify_hashes``) the sha256 of every file.

    Raises:
        DataFormatError: naming the offending file and the problem.
    """
    path = Path(path)
    meta_file = path / META_FILE
    if not path.is_dir():
        raise DataFormatError(f"{path}: split folder does not exist")
    if not meta_file.is_file():
        raise DataFormatError(f"{meta_file}: file missing")
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DataFormatError(f"{meta_file}: not valid JSON ({err})") from err
    if not isinstance(meta, dict):
        raise DataFormatError(f"{meta_file}: top level is {type(meta).__name__}, expected object")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise DataFormatError(
            f"{meta_file}: format_version {version!r}, this reader understands {FORMAT_VERSION}"
        )
    for key in ("source", "counts", "arrays"):
        if key not in meta:
            raise DataFormatError(f"{meta_file}: field '{key}' missing")
    if meta["source"] not in SOURCES:
        raise DataFormatError(f"{meta_file}: source {meta['source']!r}, allowed {SOURCES}")
    counts = meta["counts"]
    if not isinstance(counts, dict) or not isinstance(meta["arrays"], dict):
        raise DataFormatError(f"{meta_file}: 'counts' and 'arrays' must be objects")
    names = [*_REQUIRED, *(n for n in _OPTIONAL if n in meta["arrays"])]
    arrays = {n: _load_array(path, n, meta, verify_hashes) for n in names}
    n_trials = counts.get("n_trials")
    if not isinstance(n_trials, int) or n_trials < 0:
        raise DataFormatError(f"{meta_file}: counts.n_trials = {n_trials!r}, expected int >= 0")
    _check_arrays(arrays, n_trials, str(path))
    expected = {
        "n_configs": arrays["configs"].shape[0],
        "n_tendons": arrays["configs"].shape[1],
        "n_points": arrays["points"].shape[0],
    }
    for key, value in expected.items():
        if counts.get(key) != value:
            raise DataFormatError(
                f"{meta_file}: counts.{key} = {counts.get(key)!r}, arrays give {value}"
            )
    return DataSplit(
        path,
        backbones=arrays.get("backbones"),
        starts=arrays.get("starts"),
        meta=meta,
        **{n: arrays[n] for n in _REQUIRED},
    )
