"""``tdcr-bench simulate``: configurations/s and points/s of the data-set presets.

Each preset is generated from scratch into a temporary folder (fresh cache, no progress bar).
Presets listed in ``extrapolate`` are timed on a fraction: the feasibility phase runs in
full, the trial phase for ``trial_shards`` shards, and the trial time is scaled by the
number of shards the full run visits (its ``n_configs`` / ``shard_size``, as nearly every
feasible target succeeds); the record says so (``method: extrapolated``).

``seconds`` is wall-clock time; ``cpu_seconds`` the process's CPU time over all threads,
which other jobs on a shared machine do not inflate (an idle machine finishes in about
``cpu_seconds / torch_threads`` to ``cpu_seconds``).
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tdcr_mdn.config import build, to_plain
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.robot.robot import TendonRobot
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tdcr_mdn.sim.protocol import generate_dataset
from tdcr_mdn.sim.sensor import SensorConfig


class _Enough(Exception):
    """Raised from the shard hook once the timed fraction is done."""


def time_preset(
    robot: TendonRobot,
    hysteresis: HysteresisConfig,
    sensor: SensorConfig,
    protocol: DataPreset,
    meta: dict[str, Any],
    trial_shards: int | None,
) -> dict[str, Any]:
    """Generate ``protocol``'s data set (or its first ``trial_shards`` trial shards); return
    one record. ``meta`` is stored with the splits (the plain configs)."""
    stamps: dict[str, list[float]] = {"feasibility": [], "trials": []}
    cpu_stamps: dict[str, float] = {}
    points_seen: list[int] = []

    def hook(phase: str, shard: int) -> None:
        stamps[phase].append(time.perf_counter())
        cpu_stamps[phase] = time.process_time() - cpu0
        if phase == "trials" and trial_shards is not None and len(stamps["trials"]) >= trial_shards:
            raise _Enough

    with tempfile.TemporaryDirectory(prefix="tdcr-bench-sim-") as tmp:
        t0, cpu0 = time.perf_counter(), time.process_time()
        try:
            result = generate_dataset(
                robot,
                hysteresis=hysteresis,
                sensor=sensor,
                protocol=protocol,
                out_dir=Path(tmp) / "data",
                cache_dir=Path(tmp) / "cache",
                meta=meta,
                progress=False,
                after_shard=hook,
            )
        except _Enough:
            result = None
            points_seen.extend(_points_in_cache(Path(tmp) / "cache"))
        seconds, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    n = protocol.n_configs
    if result is not None:
        points = result.train.n_points + result.test.n_points
        return _record(protocol, "measured", 1.0, seconds, cpu, points, result.timings)
    assert trial_shards is not None  # only a partial run stops early
    feasibility = stamps["feasibility"][-1] - t0
    trial_time = stamps["trials"][-1] - stamps["feasibility"][-1]
    done = trial_shards * protocol.shard_size
    total_shards = math.ceil(n / protocol.shard_size)
    scale = total_shards / trial_shards
    estimate = feasibility + trial_time * scale
    cpu_estimate = cpu_stamps["feasibility"] + (cpu - cpu_stamps["feasibility"]) * scale
    points = float(np.mean(points_seen)) * n if points_seen else 0.0
    fraction = done / n
    timings = {"feasibility_s": feasibility, "trials_s": trial_time * total_shards / trial_shards}
    return _record(protocol, "extrapolated", fraction, estimate, cpu_estimate, int(points), timings)


def _points_in_cache(cache: Path) -> list[int]:
    """Points per configuration of the successful targets in the stored trial shards."""
    out = []
    for shard in sorted(cache.glob("*/trials-*.npz")):
        with np.load(shard) as z:
            counts, ok = z["counts"], z["ok"]
        out.extend(int(c) for c in counts[ok].sum(axis=1))
    return out


def _record(
    protocol: DataPreset,
    method: str,
    fraction: float,
    seconds: float,
    cpu_seconds: float,
    points: int,
    timings: dict[str, float],
) -> dict[str, Any]:
    trials = protocol.n_configs * protocol.n_starts
    return {
        "preset": protocol.name,
        "method": method,
        "torch_threads": torch.get_num_threads(),
        "timed_fraction_of_trials": round(fraction, 4),
        "configs": protocol.n_configs,
        "trials": trials,
        "points": points,
        "seconds": seconds,
        "cpu_seconds": cpu_seconds,
        "feasibility_s": timings.get("feasibility_s", float("nan")),
        "trials_s": timings.get("trials_s", float("nan")),
        "configs_per_s": protocol.n_configs / seconds,
        "trials_per_s": trials / seconds,
        "points_per_s": points / seconds,
        "points_per_capture": points / trials,
    }


def run_benchmark(
    robot: Mapping[str, Any],
    uncertainty: Mapping[str, Any],
    sensor: Mapping[str, Any],
    datasets: Mapping[str, Mapping[str, Any]],
    *,
    presets: Sequence[str],
    extrapolate: Sequence[str] | None = (),
    trial_shards: int = 6,
) -> list[dict[str, Any]]:
    """One record per preset (see the module docstring).

    Args:
        robot, uncertainty, sensor: the lab's configs (``conf/robot/``, ``conf/uncertainty/``,
            ``conf/sensor/``).
        datasets: the data presets that may be timed, by name (``conf/data/`` files).
        presets: names of ``datasets`` to time, in order.
        extrapolate: presets timed on ``trial_shards`` trial shards and extrapolated.
        trial_shards: trial shards timed of an extrapolated preset (>= 1).
    """
    unknown = [str(name) for name in presets if name not in datasets]
    if unknown:
        raise ValueError(
            f"bench.run.presets: no data preset {unknown[0]!r} among bench.run.datasets "
            f"{sorted(datasets)} (compose it there with `- /data@run.datasets.<name>: <name>`)"
        )
    shards = int(trial_shards)
    if shards < 1:
        raise ValueError(f"bench.run.trial_shards={shards}: must be >= 1")
    plain = {
        "robot": to_plain(robot),
        "uncertainty": to_plain(uncertainty),
        "sensor": to_plain(sensor),
    }
    solver = TendonRobot.from_config(plain["robot"])
    hysteresis = build(HysteresisConfig, plain["uncertainty"], field="uncertainty")
    sensor_config = build(SensorConfig, plain["sensor"], field="sensor")
    extrapolated = set(extrapolate or ())
    records = []
    for name in presets:
        preset = to_plain(datasets[name])
        protocol = build(DataPreset, preset, field="data")
        meta = {**plain, "data": preset}
        partial = shards if name in extrapolated else None
        records.append(time_preset(solver, hysteresis, sensor_config, protocol, meta, partial))
    return records
