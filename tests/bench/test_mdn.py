"""tdcr-bench mdn: which network is timed, and the in-process latency of ``predict``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from tdcr_mdn.bench.mdn import benchmark_network, measure_latency
from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.tracking.artifacts import SweepJob, SweepSummary
from tests.helpers.configs import compose_config

ARCHITECTURE = {"n_components": 2, "width": 8, "depth": 1, "activation": "tanh"}


def _network(k: int = 3) -> MixtureDensityNetwork:
    torch.manual_seed(0)
    return MixtureDensityNetwork(4, k, width=8, depth=2).eval()


def _robot() -> TendonRobot:
    return TendonRobot.from_config(compose_config("bench").robot)


def _summary(tmp_path: Path, model_dir: Path) -> Path:
    job = SweepJob(
        n_components=3,
        val_nll=-9.0,
        test_nll=-9.1,
        collapsed=False,
        epochs=1,
        best_epoch=0,
        mode={},
        val_mode={},
        mean_weights=[1 / 3] * 3,
        model_dir=str(model_dir),
        run_id=None,
        selected=True,
    )
    summary = SweepSummary(
        sweep="s",
        parent_key="pk",
        parent_run_id=None,
        selection={"job": "k03", "n_components": 3, "dead_weight": 0.01},
        jobs={"k03": job},
    )
    sweeps_dir = tmp_path / "sweeps"
    summary.write(sweeps_dir / "n_components.json")  # the default checkpoint.sweep
    return sweeps_dir


def test_network_comes_from_the_checkpoint_or_the_sweep(tmp_path: Path) -> None:
    file = _network().save(tmp_path / "k03" / "mdn.pt")
    sweeps = _summary(tmp_path, tmp_path / "k03")
    net, source = benchmark_network({"uri": str(file)}, sweeps, ARCHITECTURE, _robot())
    assert source == f"given: {file}" and net.n_components == 3
    net, source = benchmark_network({}, sweeps, ARCHITECTURE, _robot())
    assert source == "sweep-selected: k03" and net.n_components == 3


def test_without_a_sweep_the_network_is_randomly_initialised(tmp_path: Path) -> None:
    robot = _robot()
    net, source = benchmark_network({}, tmp_path / "absent", ARCHITECTURE, robot, seed=1)
    assert source.startswith("random-init")
    assert (net.n_components, net.width, net.depth) == (2, 8, 1)
    lo, hi = (limit.numpy() for limit in robot.displacement_limits)
    np.testing.assert_allclose(net.input_mean.numpy(), (lo + hi) / 2, rtol=1e-6)
    again, _ = benchmark_network({}, tmp_path / "absent", ARCHITECTURE, robot, seed=1)
    torch.testing.assert_close(again.state_dict(), net.state_dict())


def test_inline_latency_records() -> None:
    records = measure_latency(_network(), np.zeros((3, 4)), batch_sizes=(1, 8), repeats=2)
    assert [r["batch"] for r in records] == [1, 8]
    assert all(r["case"] == "inline_latency" and r["path"] == "predict" for r in records)
    assert all(r["us_per_config"] > 0 and r["configs_per_s"] > 0 for r in records)
    assert all(r["threads"] == torch.get_num_threads() for r in records)
