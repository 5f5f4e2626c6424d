"""tdcr-bench simulate: one record per preset, measured or extrapolated."""

from __future__ import annotations

import pytest
from hydra.utils import instantiate

from tests.helpers.configs import compose_config


def _cfg(*overrides: str):
    return compose_config("bench", "bench=simulate", *overrides)


def test_shipped_bench_config() -> None:
    cfg = _cfg()
    assert cfg.bench.run._target_ == "tdcr_mdn.bench.sim.run_benchmark"
    assert list(cfg.bench.run.presets) == ["nano", "default", "paper"]
    assert list(cfg.bench.run.extrapolate) == ["paper"]
    # the presets are the data group's files, composed by Hydra
    assert set(cfg.bench.run.datasets) == {"nano", "default", "paper"}
    assert cfg.bench.run.datasets.nano == compose_config("simulate", "data=nano").data


def test_extrapolated_record_on_nano() -> None:
    cfg = _cfg(
        "bench.run.presets=[nano]", "bench.run.extrapolate=[nano]", "bench.run.trial_shards=1"
    )
    (record,) = instantiate(cfg.bench.run)
    assert record["preset"] == "nano" and record["method"] == "extrapolated"
    assert record["timed_fraction_of_trials"] == 0.5  # 1 of 2 shards of 4 targets
    assert record["configs"] == 8 and record["trials"] == 32
    assert record["seconds"] > record["feasibility_s"] > 0 and record["cpu_seconds"] > 0
    assert record["points_per_capture"] > 300
    assert record["points_per_s"] == pytest.approx(record["points"] / record["seconds"])


def test_unknown_preset_is_named() -> None:
    with pytest.raises(ValueError, match="no data preset 'huge'"):
        instantiate(_cfg("bench.run.presets=[huge]").bench.run, _partial_=True)()
