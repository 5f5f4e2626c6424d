"""The data-collection protocol of the simulated lab, sharded, cached and resumable.

Following the seed paper:

1. *Feasibility.* Target configurations lie on a grid over the displacement box. Each grid
   point is solved once with the nominal (commanded) displacements; points where the rod
   solver does not converge, or a tendon would need more than the tension limit, are
   infeasible and dropped (counted).
2. *Trials.* The feasible targets are visited in a seeded random order. For each target,
   ``n_starts`` start configurations are drawn from the other feasible grid points; the
   commanded path is the straight line from start to target (sampled every ``path_step``),
   which drives the tendon hysteresis; the rod is solved at the effective displacements on
   arrival (warm-started from the nominal shape) and captured by the depth cameras. A target
   whose trials do not all converge within the tension limit is dropped (counted). Visiting
   stops once ``n_configs`` targets have succeeded.
3. *Assembly.* The first ``n_configs`` successful targets are split (seeded) into ``n_test``
   test and the rest training configurations, each split in grid order, and written with
   ``tdcr_mdn.data.write_split``.

Both phases run in shards of configurations written atomically to a cache folder keyed by
the full configuration. Every random draw of a target comes from
``SeedSequence(seed, spawn_key=(stream, grid index))``, and shard boundaries are fixed, so a
run killed at any point (or stopped by a full disk) and started again redoes only the
missing shards and writes byte-identical files. One process at a time generates a data set:
another run of the same data set waits on the lock file ``<data_dir>/<name>.lock`` and then
reuses what the first one wrote.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from tdcr_mdn.data import FORMAT_VERSION, DataFormatError, DataSplit, load_split, write_split
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.data.split import dataset_sha256
from tdcr_mdn.io import atomic_open, exclusive, read_json
from tdcr_mdn.sim.hysteresis import HysteresisConfig, effective_displacements
from tdcr_mdn.sim.sensor import DepthSensor, SensorConfig

log = logging.getLogger(__name__)

_STREAM_ORDER, _STREAM_TRIALS, _STREAM_SPLIT = 1, 2, 3
CACHE_VERSION = 2  # bump when shard or split contents change meaning (2: splits keep the starts)
# The split format the cache key was computed with. Format 2 declares the history that the
# shards of format 1 already held (the starts), so the key, and with it the shard folder, is
# that of format 1: a data set written in format 1 is rewritten in format 2 from its shards
# (``_existing`` refuses a split of another format), without simulating again.
_KEY_FORMAT_VERSION = 1


@dataclass
class GenerationResult:
    """What ``generate_dataset`` did: the splits, counts and timings."""

    train: DataSplit
    test: DataSplit
    counts: dict[str, int]
    timings: dict[str, float]
    cache_key: str
    reused: bool


def generation_summary(
    result: GenerationResult, protocol: DataPreset, seconds: float
) -> dict[str, Any]:
    """The record of one ``generate_dataset`` call that took ``seconds``: the data set's name
    and content hash, whether it was reused, its cache key, counts and timings (s)."""
    n_points = result.train.n_points + result.test.n_points
    n_configs = result.train.n_configs + result.test.n_configs
    captures = n_configs * protocol.n_starts
    summary = {
        "data": protocol.name,
        "data_sha256": dataset_sha256(result.train, result.test),
        "reused": result.reused,
        "cache_key": result.cache_key,
        "counts": {
            **result.counts,
            "train_configs": result.train.n_configs,
            "test_configs": result.test.n_configs,
            "points": n_points,
            "points_per_capture": n_points / max(captures, 1),
        },
        "timings": {**result.timings, "total_s": seconds},
    }
    if not result.reused:
        summary["timings"]["configs_per_s"] = n_configs / seconds
        summary["timings"]["points_per_s"] = n_points / seconds
    return summary


def _seed(protocol: DataPreset, stream: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(protocol.seed, spawn_key=(stream, index)))


def displacement_grid(lo: np.ndarray, hi: np.ndarray, points: int) -> np.ndarray:
    """All grid points ``[points**T, T]`` m over the box [lo, hi] (last tendon fastest)."""
    axes = [np.linspace(a, b, points) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))


def cache_key(*parts: Mapping[str, Any]) -> str:
    """sha256 (hex) of the JSON of the configs that determine the data set."""
    blob = json.dumps([CACHE_VERSION, _KEY_FORMAT_VERSION, *parts], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def _save_shard(path: Path, **arrays: np.ndarray) -> None:
    with atomic_open(path, "wb") as f:
        np.savez(f, allow_pickle=False, **arrays)


def _load_shard(path: Path) -> dict[str, np.ndarray] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError):
        return None  # not ours to trust: recompute (shards are written atomically anyway)


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


class Lab:
    """Robot + hysteresis + sensor: solves and captures batches of trials."""

    def __init__(self, robot: Any, hysteresis: HysteresisConfig, sensor: SensorConfig) -> None:
        self.robot = robot
        self.hysteresis = hysteresis
        self.sensor = DepthSensor(sensor)
        self.faces = np.asarray(robot.body_faces())
        self.tension_limit = float(robot.tension_limit)

    def feasible(self, d: np.ndarray, init: Any = None) -> tuple[np.ndarray, np.ndarray, Any]:
        """Solve [B, T] m; return (converged [B], within tension limit [B], solution).

        The displacement box bounds the *commanded* displacements; the effective ones may
        leave it by the play, so the robot's box check is off here.
        """
        sol = self.robot.solve_displacements(d, init=init, check_limits=False)
        converged = _numpy(sol.converged).astype(bool)
        tensions = _numpy(sol.tensions)
        within = np.all(np.isfinite(tensions) & (tensions <= self.tension_limit), axis=1)
        return converged, within, sol


def run_feasibility(
    lab: Lab,
    grid: np.ndarray,
    batch: int,
    cache: Path,
    progress: Any = None,
    after_shard: Callable[[str, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Solve every grid point ``[G, T]`` m once: (converged [G], within tension limit [G])."""
    converged = np.zeros(len(grid), dtype=bool)
    within = np.zeros(len(grid), dtype=bool)
    for shard, start in enumerate(range(0, len(grid), batch)):
        path = cache / f"feasible-{shard:05d}.npz"
        stored = _load_shard(path)
        if stored is None:
            ok, lim, _ = lab.feasible(grid[start : start + batch])
            _save_shard(path, converged=ok, within=lim)
            stored = {"converged": ok, "within": lim}
            if after_shard is not None:
                after_shard("feasibility", shard)
        converged[start : start + batch] = stored["converged"]
        within[start : start + batch] = stored["within"]
        if progress is not None:
            progress.update(min(batch, len(grid) - start))
    return converged, within


def simulate_trials(
    lab: Lab,
    targets: np.ndarray,
    starts: np.ndarray,
    rngs: list[np.random.Generator],
    path_step: float,
) -> dict[str, Any]:
    """Move from each start to its target, solve and capture.

    Args:
        lab: robot, hysteresis and sensor.
        targets: ``[n, T]`` m commanded target displacements.
        starts: ``[n, M, T]`` m commanded start displacements.
        rngs: one generator per target (draws its hysteresis state, noise and sensor noise).
        path_step: path sampling, m.

    Returns:
        ``ok`` [n] bool (all trials converged within the tension limit), ``effective``
        [n, M, T] m, ``backbones`` [n, M, S, 3] m, ``clouds`` (list of n lists of M arrays
        [k, 3] m), ``tip`` [n, M, 3] m.
    """
    n, m, t = starts.shape
    effective = np.empty((n, m, t))
    for i in range(n):
        effective[i] = effective_displacements(
            lab.hysteresis, starts[i], np.repeat(targets[i][None], m, axis=0), rngs[i], path_step
        )
    nominal_ok, nominal_lim, nominal = lab.feasible(targets)
    init = _repeat_solution(nominal, m)
    converged, within, sol = lab.feasible(effective.reshape(n * m, t), init=init)
    ok = (converged & within).reshape(n, m).all(axis=1) & nominal_ok & nominal_lim
    positions = _numpy(sol.positions).reshape(n, m, -1, 3)
    vertices = np.asarray(lab.robot.body_vertices(sol)).reshape(n, m, -1, 3)
    clouds = []
    for i in range(n):
        clouds.append(
            [
                lab.sensor.capture(vertices[i, j], lab.faces, rngs[i])
                if ok[i]
                else np.zeros((0, 3))
                for j in range(m)
            ]
        )
    return {
        "ok": ok,
        "effective": effective,
        "backbones": positions,
        "tip": positions[:, :, -1],
        "clouds": clouds,
    }


def _repeat_solution(sol: Any, repeats: int) -> Any:
    """Warm start for ``repeats`` trials per configuration: each solution repeated in order."""
    index = np.repeat(np.arange(len(_numpy(sol.converged))), repeats)
    return sol[index]


def _draw_starts(
    rng: np.random.Generator, feasible: np.ndarray, target_index: int, grid: np.ndarray, m: int
) -> np.ndarray:
    """``m`` start configurations [m, T] m: random feasible grid points other than the target."""
    others = feasible[feasible != target_index]
    if len(others) == 0:
        raise ValueError("only one feasible configuration: no start can differ from the target")
    return grid[rng.choice(others, size=m, replace=len(others) < m)]


def generate_dataset(
    robot: Any,
    *,
    hysteresis: HysteresisConfig,
    sensor: SensorConfig,
    protocol: DataPreset,
    out_dir: str | Path,
    cache_dir: str | Path,
    meta: Mapping[str, Any],
    progress: bool = True,
    after_shard: Callable[[str, int], None] | None = None,
) -> GenerationResult:
    """Run the protocol (module docstring) and write ``out_dir/{train,test}``.

    Args:
        robot: a ``tdcr_mdn.robot.TendonRobot``.
        hysteresis, sensor, protocol: the typed configs.
        out_dir: the data set folder (``<data_dir>/<name>``).
        cache_dir: shards go to ``cache_dir/<name>-<key>/``.
        meta: JSON-able ``robot``/``sensor``/``uncertainty``/``data`` config dicts recorded in
            ``meta.json`` and hashed into the cache key.
        progress: show tqdm progress bars.
        after_shard: called as ``after_shard(phase, shard_index)`` after each shard is stored
            (tests use it to interrupt a run).

    Returns:
        The loaded splits, counts, timings (s), cache key and whether the splits were reused.

    Another process generating ``out_dir`` holds its lock (``<out_dir>.lock``): this call
    waits for it, then reuses the data set when it was generated with the same configuration.
    """
    out_dir = Path(out_dir)
    lock = out_dir.with_name(out_dir.name + ".lock")
    with exclusive(lock, f"data set {out_dir}", wait=True, on_wait=log.warning):
        return _generate(
            robot,
            hysteresis=hysteresis,
            sensor=sensor,
            protocol=protocol,
            out_dir=out_dir,
            cache_dir=Path(cache_dir),
            meta=meta,
            progress=progress,
            after_shard=after_shard,
        )


def _generate(
    robot: Any,
    *,
    hysteresis: HysteresisConfig,
    sensor: SensorConfig,
    protocol: DataPreset,
    out_dir: Path,
    cache_dir: Path,
    meta: Mapping[str, Any],
    progress: bool,
    after_shard: Callable[[str, int], None] | None,
) -> GenerationResult:
    """:func:`generate_dataset` under the data set's lock."""
    key = cache_key(dict(meta), asdict(protocol), asdict(hysteresis), asdict(sensor))
    reused = _existing(out_dir, key)
    if reused is not None:
        train, test = reused
        return GenerationResult(
            train, test, dict(train.meta["generation"]["counts"]), {}, key, True
        )
    _check_same_robot(out_dir, meta)
    cache = cache_dir / f"{protocol.name}-{key[:16]}"
    cache.mkdir(parents=True, exist_ok=True)
    lab = Lab(robot, hysteresis, sensor)
    lo, hi = (np.asarray(_numpy(v), dtype=np.float64) for v in robot.displacement_limits)
    grid = displacement_grid(lo, hi, protocol.points_per_tendon(len(lo)))
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    with tqdm(total=len(grid), desc=f"{protocol.name}: feasibility", disable=not progress) as bar:
        converged, within = run_feasibility(
            lab, grid, protocol.feasibility_batch, cache, bar, after_shard
        )
    timings["feasibility_s"] = time.perf_counter() - t0
    feasible = np.flatnonzero(converged & within)
    if len(feasible) < protocol.n_configs:
        raise ValueError(
            f"data.n_configs={protocol.n_configs} but only {len(feasible)} of {len(grid)} grid "
            f"points are feasible: raise data.grid_points (now {protocol.grid_points}) or, for "
            f"{len(lo)} tendons, data.max_grid_size (now {protocol.max_grid_size})"
        )
    order = feasible[_seed(protocol, _STREAM_ORDER, 0).permutation(len(feasible))]

    t0 = time.perf_counter()
    kept, counts = _run_trials(lab, grid, feasible, order, protocol, cache, progress, after_shard)
    timings["trials_s"] = time.perf_counter() - t0
    counts = {
        "grid_points": len(grid),
        "feasible": len(feasible),
        "dropped_unconverged": int((~converged).sum()),
        "dropped_tension_limit": int((converged & ~within).sum()),
        **counts,
        "configs": protocol.n_configs,
        "trials": protocol.n_configs * protocol.n_starts,
    }

    t0 = time.perf_counter()
    train, test = _assemble(out_dir, kept, grid, meta, protocol, counts, key)
    timings["assembly_s"] = time.perf_counter() - t0
    return GenerationResult(train, test, counts, timings, key, False)


def _check_same_robot(out_dir: Path, meta: Mapping[str, Any]) -> None:
    """Refuse to replace a data set of another robot: a regenerated data set replaces the
    one at ``out_dir`` only when both describe the same robot (by ``robot.name``)."""
    ours = (meta.get("robot") or {}).get("name")
    for split in ("train", "test"):
        try:
            theirs = read_json(out_dir / split / "meta.json")  # None: no data set there
        except ValueError:  # unreadable: nothing to protect, the writer replaces it
            continue
        other = (theirs.get("robot") or {}).get("name") if isinstance(theirs, dict) else None
        if other and ours and other != ours:
            raise ValueError(
                f"{out_dir} holds a data set of robot {other!r}; generating one of robot "
                f"{ours!r} there would replace it: give this robot folders of its own "
                f"(paths=<robot>, e.g. conf/paths/rao_2seg.yaml, or paths.data_dir=...), "
                f"another data.name, or delete {out_dir} first"
            )


def _run_trials(
    lab: Lab,
    grid: np.ndarray,
    feasible: np.ndarray,
    order: np.ndarray,
    protocol: DataPreset,
    cache: Path,
    progress: bool,
    after_shard: Callable[[str, int], None] | None,
) -> tuple[list[tuple[int, dict[str, Any]]], dict[str, int]]:
    """Visit the targets in ``order`` shard by shard until ``n_configs`` have succeeded.

    Returns the first ``n_configs`` successful targets as ``(grid index, clouds and
    backbones)`` and the counts ``dropped_trials`` and ``visited``.
    """
    kept: list[tuple[int, dict[str, Any]]] = []
    dropped_trials = 0
    n_done = 0
    with tqdm(
        total=protocol.n_configs, desc=f"{protocol.name}: trials", disable=not progress
    ) as bar:
        for shard, start in enumerate(range(0, len(order), protocol.shard_size)):
            if len(kept) >= protocol.n_configs:
                break
            indices = order[start : start + protocol.shard_size]
            path = cache / f"trials-{shard:05d}.npz"
            stored = _load_shard(path)
            if stored is None:
                stored = _trial_shard(lab, grid, feasible, indices, protocol)
                _save_shard(path, **stored)
                if after_shard is not None:
                    after_shard("trials", shard)
            n_done += len(indices)
            before = len(kept)
            kept.extend(_unpack_shard(stored, indices))
            dropped_trials += len(indices) - (len(kept) - before)
            bar.update(min(len(kept), protocol.n_configs) - min(before, protocol.n_configs))
    if len(kept) < protocol.n_configs:
        raise ValueError(
            f"data.n_configs={protocol.n_configs}: only {len(kept)} feasible targets had all "
            f"{protocol.n_starts} trials converge; raise data.grid_points"
        )
    return kept[: protocol.n_configs], {"dropped_trials": dropped_trials, "visited": n_done}


def _assemble(
    out_dir: Path,
    kept: list[tuple[int, dict[str, Any]]],
    grid: np.ndarray,
    meta: Mapping[str, Any],
    protocol: DataPreset,
    counts: Mapping[str, int],
    key: str,
) -> tuple[DataSplit, DataSplit]:
    """Split the kept targets (seeded) into test and train and write both, in grid order."""
    test_pick = _seed(protocol, _STREAM_SPLIT, 0).permutation(protocol.n_configs)[: protocol.n_test]
    is_test = np.zeros(protocol.n_configs, dtype=bool)
    is_test[test_pick] = True
    splits = {}
    for name, mask in (("train", ~is_test), ("test", is_test)):
        chosen = sorted((kept[i] for i in np.flatnonzero(mask)), key=lambda item: item[0])
        splits[name] = _write(out_dir / name, name, chosen, grid, meta, protocol, counts, key)
    return splits["train"], splits["test"]


def _trial_shard(
    lab: Lab, grid: np.ndarray, feasible: np.ndarray, indices: np.ndarray, protocol: DataPreset
) -> dict[str, np.ndarray]:
    rngs = [_seed(protocol, _STREAM_TRIALS, int(i)) for i in indices]
    starts = np.stack(
        [
            _draw_starts(rng, feasible, int(i), grid, protocol.n_starts)
            for rng, i in zip(rngs, indices, strict=True)
        ]
    )
    result = simulate_trials(lab, grid[indices], starts, rngs, protocol.path_step)
    counts = np.array([[len(c) for c in row] for row in result["clouds"]], dtype=np.int64)
    points = [c for row in result["clouds"] for c in row]
    return {
        "indices": indices.astype(np.int64),
        "ok": result["ok"],
        "starts": starts,
        "effective": result["effective"],
        "backbones": result["backbones"].astype(np.float32),
        "counts": counts,
        "points": (np.concatenate(points) if points else np.zeros((0, 3))).astype(np.float32),
    }


def _unpack_shard(stored: dict[str, np.ndarray], indices: np.ndarray) -> list[tuple[int, dict]]:
    if not np.array_equal(stored["indices"], indices):
        raise DataFormatError("trial shard does not match its configurations: clear the cache")
    ends = np.cumsum(stored["counts"].reshape(-1))
    starts = ends - stored["counts"].reshape(-1)
    m = stored["counts"].shape[1]
    out = []
    for k, index in enumerate(indices):
        if not stored["ok"][k]:
            continue
        rows = range(k * m, (k + 1) * m)
        clouds = [stored["points"][starts[r] : ends[r]] for r in rows]
        item = {
            "clouds": clouds,
            "backbones": stored["backbones"][k],
            "starts": stored["starts"][k],
        }
        out.append((int(index), item))
    return out


def _write(
    path: Path,
    split: str,
    chosen: list[tuple[int, dict]],
    grid: np.ndarray,
    meta: Mapping[str, Any],
    protocol: DataPreset,
    counts: Mapping[str, int],
    key: str,
) -> DataSplit:
    m = protocol.n_starts
    indices = np.array([i for i, _ in chosen], dtype=np.int64)
    sizes = [len(c) for _, item in chosen for c in item["clouds"]]
    points = [c for _, item in chosen for c in item["clouds"]]
    per_config = np.array(sizes, dtype=np.int64).reshape(-1, m).sum(axis=1)
    trial = np.concatenate(
        [
            np.full(len(c), j, dtype=np.int32)
            for _, item in chosen
            for j, c in enumerate(item["clouds"])
        ]
        or [np.zeros(0, dtype=np.int32)]
    )
    write_split(
        path,
        configs=grid[indices] if len(indices) else np.zeros((0, grid.shape[1])),
        offsets=np.concatenate([[0], np.cumsum(per_config)]).astype(np.int64),
        points=np.concatenate(points) if points else np.zeros((0, 3), np.float32),
        trial=trial,
        backbones=(
            np.stack([item["backbones"] for _, item in chosen])
            if chosen
            else np.zeros((0, m, 1, 3), np.float32)
        ),
        starts=(
            np.stack([item["starts"] for _, item in chosen])
            if chosen
            else np.zeros((0, m, grid.shape[1]), np.float32)
        ),
        meta={
            **dict(meta),
            "source": "simulated",
            "split": split,
            "seed": protocol.seed,
            "grid_indices": indices.tolist(),
            "counts": {"n_trials": m},
            "generation": {"cache_key": key, "counts": dict(counts)},
        },
    )
    return load_split(path)


def _existing(out_dir: Path, key: str) -> tuple[DataSplit, DataSplit] | None:
    """Both splits, if they exist, are valid, were generated with ``key`` and are in the
    format written now (an older one is rewritten from the shards)."""
    try:
        train, test = (load_split(out_dir / s) for s in ("train", "test"))
    except DataFormatError:
        return None
    for split in (train, test):
        if split.meta.get("generation", {}).get("cache_key") != key:
            return None
        if split.meta.get("format_version") != FORMAT_VERSION:
            log.info("%s: format version %s, rewriting it in format %d from the cache",
                     split.path, split.meta.get("format_version"), FORMAT_VERSION)  # fmt: skip
            return None
    return train, test


# the simulate stage's headline metrics (tdcr_mdn.headline) of generation_summary's record
SIMULATE_HEADLINE = {
    name: f"counts.{name}"
    for name in (
        "configs",
        "train_configs",
        "test_configs",
        "trials",
        "points",
        "points_per_capture",
        "feasible",
        "dropped_tension_limit",
        "dropped_unconverged",
        "dropped_trials",
    )
} | {"seconds": "timings.total_s"}
