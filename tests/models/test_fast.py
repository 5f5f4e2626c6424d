"""Fused forward passes equal the torch network; the benchmark produces its records."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.models.fast import FusedMDN, FusedTorchMDN, max_relative_error
from tdcr_mdn.tracking.runs import record_metrics
from tests.helpers.configs import compose_config


@pytest.mark.parametrize("activation", ["tanh", "silu", "relu", "gelu", "elu", "leaky_relu"])
def test_fused_paths_match_predict(activation: str) -> None:
    torch.manual_seed(1)
    net = MixtureDensityNetwork(
        4,
        3,
        width=24,
        depth=3,
        activation=activation,
        input_mean=[0.01] * 4,
        input_scale=[0.012] * 4,
        output_mean=[0.01, -0.02, 0.1],
        output_scale=[0.004, 0.006, 0.05],
    )
    d = np.random.default_rng(0).uniform(-0.01, 0.04, size=(70, 4)).astype(np.float32)
    assert max_relative_error(net, FusedMDN(net), d) < 1e-5
    assert max_relative_error(net, FusedTorchMDN(net, chunk=32), d) < 1e-5  # several chunks
    fused = FusedMDN(net)
    weights, means, factors = fused(d[:1])
    ref = net.predict(torch.from_numpy(d[:1]))
    np.testing.assert_allclose(weights, ref.weights.numpy(), rtol=1e-5)
    np.testing.assert_allclose(means, ref.means.numpy(), rtol=1e-5, atol=1e-7)
    assert np.all(np.tril(factors, -1) == 0)
    gmm = fused.mixture(d[:5])
    x = torch.from_numpy(d[:5, None, :3]).repeat(1, 4, 1)
    torch.testing.assert_close(
        gmm.log_prob(x), net.predict(torch.from_numpy(d[:5])).log_prob(x), rtol=1e-4, atol=1e-3
    )


def test_benchmark_records(tmp_path: Path) -> None:
    cfg = compose_config(
        "bench",
        "bench=mdn",
        f"paths.root_dir={tmp_path}",
        "bench.run.batches=[1,16]",
        "bench.run.cosserat_batches=[1,2]",
        "bench.run.cosserat_repeats=1",
        "bench.run.min_seconds=0.005",
        "bench.run.repeats=1",
        "bench.run.gemm_size=128",
        "bench.run.architecture.width=16",
    )
    assert cfg.bench.run._target_ == "tdcr_mdn.bench.mdn.run_benchmark"
    records = instantiate(cfg.bench.run)
    cases = [r["case"] for r in records]
    assert cases.count("mdn") == 2 * 4 and "cosserat" in cases and "matmul_peak" in cases
    model = records[0]
    assert model["source"].startswith("random-init")
    # every metric name tdcr-bench logs is one MLflow accepts
    assert all(re.fullmatch(r"[\w\-. :/]+", name) for name in record_metrics(records, "bench"))
    assert model["numpy_fused_max_rel_error"] < 1e-5
    summary = records[-1]
    assert summary["case"] == "summary" and summary["single_speedup"] > 0
    assert summary["batched_speedup"] > 0
    for r in records:
        if r["case"] == "mdn":
            assert r["us_per_config"] > 0 and 0 < r["pct_of_peak"]
