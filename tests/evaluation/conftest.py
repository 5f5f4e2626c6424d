"""Random mixtures at the scales of the robot (components millimetres wide, centimetres apart),
and one evaluation of a tiny MDN on synthetic arcs shared by the evaluation tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch

from tdcr_mdn.bench.mdn import measure_latency
from tdcr_mdn.data import load_split
from tdcr_mdn.evaluation import EvaluationReport, SweepModel, evaluate_model, timing_records
from tdcr_mdn.models import GaussianMixture
from tests.evaluation.arcs import SETTINGS, ArcRobot, train_network, write_arc_split


def _random_mixture(
    batch: int, k: int, seed: int, *, sd_mm: float = 2.0, spread_mm: float = 30.0
) -> GaussianMixture:
    """Batch of K-component mixtures: means spread over ``spread_mm``, anisotropic
    covariances with standard deviations around ``sd_mm`` (all in metres)."""
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet(np.full(k, 3.0), size=batch)
    means = rng.normal(scale=spread_mm * 1e-3, size=(batch, k, 3))
    sd = sd_mm * 1e-3 * rng.uniform(0.5, 1.5, size=(batch, k, 3))
    rot = np.linalg.qr(rng.normal(size=(batch, k, 3, 3)))[0]
    cov = rot @ (sd[..., :, None] ** 2 * np.eye(3)) @ np.swapaxes(rot, -1, -2)
    factors = np.swapaxes(np.linalg.cholesky(np.linalg.inv(cov)), -1, -2)
    return GaussianMixture.from_numpy(weights, means, np.triu(factors))


@pytest.fixture
def random_mixture() -> Callable[..., GaussianMixture]:
    return _random_mixture


def scale_covariances(gmm: GaussianMixture, factor: float) -> GaussianMixture:
    """Same mixture with every covariance multiplied by ``factor``."""
    return GaussianMixture(
        weights=gmm.weights,
        means=gmm.means,
        precision_factors=gmm.precision_factors / factor**0.5,
    )


@pytest.fixture
def scaled() -> Callable[[GaussianMixture, float], GaussianMixture]:
    return scale_covariances


@pytest.fixture
def generator() -> Callable[[int], torch.Generator]:
    return lambda seed: torch.Generator().manual_seed(seed)


# ---------------------------------------------------------------------- arc data and a report
@pytest.fixture(scope="package")
def arc_data(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Train (40) and test (10) arc splits with backbones, and MDNs with K = 1, 2, 3."""
    root = tmp_path_factory.mktemp("arcs")
    train = load_split(write_arc_split(root / "train", 40, seed=1))
    test = load_split(write_arc_split(root / "test", 10, seed=2))
    nets = {k: train_network(train, k) for k in (1, 2, 3)}
    return {"root": root, "train": train, "test": test, "nets": nets}


@pytest.fixture(scope="package")
def report(arc_data: dict) -> EvaluationReport:
    """The K = 2 model's evaluation with both baselines, the sweep of all three and timing."""
    nets, skipped = arc_data["nets"], {}
    return evaluate_model(
        nets[2],
        arc_data["test"],
        settings=SETTINGS,
        train_split=arc_data["train"],
        robot=ArcRobot(),
        sweep_models=[SweepModel(f"k{k:02d}", n, {"val_nll": -1.0}) for k, n in nets.items()],
        dead_weight=0.01,
        timing=timing_records(None, measure_latency, nets[2], arc_data["test"], SETTINGS, skipped),
    )
