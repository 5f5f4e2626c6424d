"""tdcr-bench simulate: one record per preset, measured or extrapolated."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_dir

from tdcr_mdn.bench.sim import run_benchmark
from tests.helpers.paths import CONF_DIR


def _cfg(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="bench", overrides=["bench=simulate", *overrides])


def test_shipped_bench_config() -> None:
    cfg = _cfg()
    assert cfg.bench.target == "tdcr_mdn.bench.sim:run_benchmark"
    assert list(cfg.bench.presets) == ["nano", "default", "paper"]
    assert list(cfg.bench.extrapolate) == ["paper"]


def test_extrapolated_record_on_nano() -> None:
    (record,) = run_benchmark(
        _cfg("bench.presets=[nano]", "bench.extrapolate=[nano]", "bench.trial_shards=1")
    )
    assert record["preset"] == "nano" and record["method"] == "extrapolated"
    assert record["timed_fraction_of_trials"] == 0.5  # 1 of 2 shards of 4 targets
    assert record["configs"] == 8 and record["trials"] == 32
    assert record["seconds"] > record["feasibility_s"] > 0 and record["cpu_seconds"] > 0
    assert record["points_per_capture"] > 300
    assert record["points_per_s"] == pytest.approx(record["points"] / record["seconds"])


def test_unknown_preset_is_named() -> None:
    with pytest.raises(ValueError, match="no data preset 'huge'"):
        run_benchmark(_cfg("bench.presets=[huge]"))
