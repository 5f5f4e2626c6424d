"""Mode-collapse statistics: uniform, collapsed and specialised weights."""

from __future__ import annotations

import numpy as np
import pytest

from tdcr_mdn.evaluation import mode_collapse_statistics, mode_collapse_table


def test_uniform_and_collapsed_weights():
    uniform = mode_collapse_statistics(np.full((4, 5), 0.2))
    assert uniform["mode/effective_k"] == pytest.approx(5.0)
    assert uniform["mode/effective_k_per_config"] == pytest.approx(5.0)
    assert uniform["mode/min_weight"] == pytest.approx(0.2)
    assert uniform["mode/dead_fraction"] == 0.0
    collapsed = mode_collapse_statistics(np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    assert collapsed["mode/effective_k"] == pytest.approx(1.0)
    assert collapsed["mode/effective_k_per_config"] == pytest.approx(1.0)
    assert collapsed["mode/min_weight"] == 0.0
    assert collapsed["mode/dead_fraction"] == pytest.approx(0.75)


def test_specialised_components_are_not_dead():
    # component 0 serves config 0, component 1 config 1: both alive over the split,
    # while each configuration uses about one component
    w = np.array([[0.995, 0.004, 0.001], [0.004, 0.995, 0.001]])
    stats = mode_collapse_statistics(w, dead_weight=0.01)
    assert stats["mode/dead_fraction"] == pytest.approx(1 / 3)
    assert stats["mode/min_weight"] == pytest.approx(0.001)
    mean = w.mean(0)
    assert stats["mode/effective_k"] == pytest.approx(np.exp(-(mean * np.log(mean)).sum()))
    h = -(w[0] * np.log(w[0])).sum()
    assert stats["mode/effective_k_per_config"] == pytest.approx(np.exp(h))
    assert stats["mode/effective_k"] > 2 > 1.1 > stats["mode/effective_k_per_config"]


def test_table_per_k():
    rows = mode_collapse_table({2: np.full((3, 2), 0.5), 1: np.ones((3, 1))}, {1: 3.2, 2: 2.9})
    assert [r["n_components"] for r in rows] == [1, 2]
    assert rows[1]["nll"] == 2.9 and rows[1]["mode/effective_k"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="same K"):
        mode_collapse_table({1: np.ones((3, 1))}, {2: 1.0})
    with pytest.raises(ValueError, match=r"\[B, 3\]"):
        mode_collapse_table({3: np.full((3, 2), 0.5)}, {3: 1.0})
    with pytest.raises(ValueError, match="sum to 1"):
        mode_collapse_statistics(np.full((2, 2), 0.3))
    with pytest.raises(ValueError, match="dead_weight"):
        mode_collapse_statistics(np.full((2, 2), 0.5), dead_weight=1.5)
