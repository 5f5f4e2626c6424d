"""The robot benchmark composes with the bench config and returns one record per case/batch."""

from __future__ import annotations

import pytest
from hydra.utils import instantiate

from tests.helpers.configs import compose_config


def test_benchmark_records():
    cfg = compose_config(
        "bench", "bench=robot", "bench.run.batch_sizes=[1,3]", "bench.run.repeats=1"
    )
    assert cfg.bench.run._target_ == "tdcr_mdn.bench.robot.run_benchmark"
    records = instantiate(cfg.bench.run)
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
    cfg = compose_config("bench", "bench=robot", "bench.run.cases=[warp]")
    with pytest.raises(ValueError, match=r"bench\.run\.cases: unknown \['warp'\]"):
        instantiate(cfg.bench.run, _partial_=True)()  # unwrapped by Hydra, as tdcr-bench does
