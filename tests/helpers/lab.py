"""A small simulated lab data set, with the simulator's true effective displacement of each
capture (read from the protocol's trial shards: for tests of the fit, never used by it)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from tdcr_mdn.config import build
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tdcr_mdn.sim.protocol import GenerationResult, generate_dataset
from tdcr_mdn.sim.sensor import SensorConfig
from tests.helpers.configs import compose_config


def simulated_lab(
    tmp: Path, **preset: Any
) -> tuple[TendonRobot, GenerationResult, dict[int, np.ndarray]]:
    """``(robot, result, truth)``: the default lab (``conf/simulate.yaml``) run with the data
    preset ``preset`` into ``tmp``; ``truth[grid_index]`` is ``[n_starts, T]`` m, the true
    effective displacements of that configuration's trials."""
    cfg = compose_config("simulate")
    plain = {
        group: OmegaConf.to_container(cfg[group], resolve=True)
        for group in ("robot", "sensor", "uncertainty")
    }
    robot = TendonRobot.from_config(plain["robot"])
    protocol = DataPreset(**{"name": "lab", "feasibility_batch": 256, **preset})
    result = generate_dataset(
        robot,
        hysteresis=build(HysteresisConfig, plain["uncertainty"], field="uncertainty"),
        sensor=build(SensorConfig, plain["sensor"], field="sensor"),
        protocol=protocol,
        out_dir=tmp / "data",
        cache_dir=tmp / "cache",
        meta={**plain, "data": dataclasses.asdict(protocol)},
        progress=False,
    )
    truth: dict[int, np.ndarray] = {}
    for shard in sorted(Path(tmp / "cache").rglob("trials-*.npz")):
        with np.load(shard) as stored:
            truth.update(zip(stored["indices"].tolist(), stored["effective"], strict=True))
    return robot, result, truth
