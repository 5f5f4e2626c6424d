"""Shared fixtures: a small toy data set in the on-disk format (seconds to train on)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tdcr_mdn.data.toy import write_toy_dataset


@pytest.fixture(scope="session")
def toy_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``<dir>/{train,test}``: 48 train and 8 test configurations, 200 points each."""
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "nano", n_train=48, n_test=8)
