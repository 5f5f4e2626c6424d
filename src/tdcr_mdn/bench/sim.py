"""``tdcr-bench simulate``: configurations/s and points/s of the data-set presets.

Each preset is generated from scratch into a temporary folder (fresh cache, no progress bar).
Presets listed in ``bench.extrapolate`` are timed on a fraction: the feasibility phase runs in
full, the trial phase for ``bench.trial_shards`` shards, and the trial time is scaled by the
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
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.cli import CONF_DIR
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tdcr_mdn.sim.protocol import ProtocolConfig, generate_dataset
from tdcr_mdn.sim.sensor import SensorConfig
from tdcr_mdn.threads import torch_threads


class _Enough(Exception):
    """Raised from the shard hook once the timed fraction is done."""


def _preset(name: str) -> dict[str, Any]:
    path = CONF_DIR / "data" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"bench.presets: no data preset {name!r} ({path.name} not in conf/data)")
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)


def time_preset(
    robot: Any, plain: dict[str, Any], preset: dict[str, Any], trial_shards: int | None
) -> dict[str, Any]:
    """Generate ``preset`` (or its first ``trial_shards`` trial shards); return one record."""
    protocol = ProtocolConfig.from_config(preset)
    stamps: dict[str, list[float]] = {"feasibility": [], "trials": []}
    points_seen: list[int] = []

    cpu_stamps: dict[str, float] = {}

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
                hysteresis=HysteresisConfig.from_config(plain["uncertainty"]),
                sensor=SensorConfig.from_config(plain["sensor"]),
                protocol=protocol,
                out_dir=Path(tmp) / "data",
                cache_dir=Path(tmp) / "cache",
                meta={**plain, "data": preset},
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
    protocol: ProtocolConfig,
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


def run_benchmark(cfg: DictConfig) -> list[dict[str, Any]]:
    """One record per preset in ``cfg.bench.presets`` (see the module docstring)."""
    from tdcr_mdn.robot import TendonRobot

    with torch_threads(cfg.bench.get("threads"), "bench.threads"):
        robot = TendonRobot.from_config(cfg.robot)
        plain = {
            group: OmegaConf.to_container(cfg[group], resolve=True)
            for group in ("robot", "uncertainty", "sensor")
        }
        extrapolate = set(cfg.bench.get("extrapolate") or [])
        shards = int(cfg.bench.trial_shards)
        if shards < 1:
            raise ValueError(f"bench.trial_shards={shards}: must be >= 1")
        return [
            time_preset(robot, plain, _preset(str(name)), shards if name in extrapolate else None)
            for name in cfg.bench.presets
        ]
