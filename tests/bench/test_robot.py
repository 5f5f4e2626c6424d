"""The robot benchmark composes with the bench config and returns one record per case/batch."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_dir

from tdcr_mdn.bench.robot import run_benchmark
from tests.helpers.paths import CONF_DIR as CONF


def test_benchmark_records():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(
            config_name="bench",
            overrides=["bench=robot", "bench.batch_sizes=[1,3]", "bench.repeats=1"],
        )
    assert cfg.bench.target == "tdcr_mdn.bench.robot:run_benchmark"
    records = run_benchmark(cfg)
    assert [(r["case"], r["batch"]) for r in records] == [
        (c, b)
        for c in ("tension_noload", "tension_gravity", "displacement_gravity")
        for b in (1, 3)
    ]
    for r in records:
        assert r["configs_per_s"] > 0
        assert r["seconds_per_config"] == pytest.approx(1.0 / r["configs_per_s"])
        assert r["converged"] == 1.0


def test_benchmark_rejects_unknown_case():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="bench", overrides=["bench=robot", "bench.cases=[warp]"])
    with pytest.raises(ValueError, match=r"bench\.cases: unknown \['warp'\]"):
        run_benchmark(cfg)
