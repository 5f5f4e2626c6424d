"""A temporary SQLite MLflow store shared by the tracking tests (creating one takes seconds)."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest
import torch

from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.tracking.runs import Tracker


@pytest.fixture(scope="session")
def store(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """``(sqlite URI, artifact folder)`` of a store for this test session."""
    root = tmp_path_factory.mktemp("tracking-store")
    return f"sqlite:///{root / 'mlflow.db'}", root / "artifacts"


@pytest.fixture
def tracker(store: tuple[str, Path], monkeypatch: pytest.MonkeyPatch) -> Tracker:
    """A tracker on a fresh experiment of the session's store."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    uri, artifacts = store
    return Tracker.connect(uri, f"test-{uuid.uuid4().hex[:8]}", str(artifacts))


@pytest.fixture
def network() -> MixtureDensityNetwork:
    torch.manual_seed(0)
    return MixtureDensityNetwork(n_tendons=4, n_components=2, width=8, depth=1).eval()
