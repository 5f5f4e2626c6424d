"""Training figures: labels that neither overlap nor leave the figure, colours explained,
units in one style."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tdcr_mdn.data.split import load_split
from tdcr_mdn.models.figures import nll_vs_k_figure, offsets_figure, samples_figure
from tdcr_mdn.models.network import MixtureDensityNetwork
from tests.helpers.figures import bad_unit_labels, clipped_texts, overlapping_texts


def _network(split, k: int, spread: float) -> MixtureDensityNetwork:
    torch.manual_seed(0)
    centre = np.asarray(split.points).mean(axis=0).tolist()
    return MixtureDensityNetwork(
        split.n_tendons, k, width=16, depth=1, output_mean=centre, output_scale=[spread] * 3
    )


@pytest.mark.parametrize(
    ("k", "columns", "spread"),
    [(3, 4, 0.03), (10, 1, 0.03), (2, 3, 3.0)],  # 3.0 m: an untrained net's wide samples
)
def test_samples_figure_labels_fit_and_colours_are_named(
    toy_data: Path, k: int, columns: int, spread: float
) -> None:
    split = load_split(toy_data / "test")
    fig = samples_figure(_network(split, k, spread), split, list(range(columns)), n_points=150)
    assert overlapping_texts(fig) == []
    assert clipped_texts(fig) == []
    assert bad_unit_labels(fig) == []
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == [f"component {i + 1}" for i in range(k)]
    assert "mixture component" in legend.get_title().get_text()
    bottom = fig.axes[1]  # column 0, bottom row
    colours = {tuple(c) for c in np.round(bottom.collections[0].get_facecolor(), 3)}
    named = {tuple(np.round(h.get_color(), 3)) for h in legend.legend_handles}
    assert {c[:3] for c in colours} <= {c[:3] for c in named}


def test_summary_figures_label_units_in_one_style() -> None:
    rows = [
        {"n_components": k, "val_nll": -9.0 - k, "test_nll": -8.9 - k, "collapsed": k == 3}
        for k in (1, 2, 3)
    ]
    rows[1]["selected"] = True
    rng = np.random.default_rng(0)
    offsets = offsets_figure(
        rng.normal(size=(30, 4)) * 1e-3,
        rng.normal(size=(30, 4)) * 1e-3,
        {"train": [3.0, 2.0], "val": [3.1, 2.2]},
    )
    for fig in (nll_vs_k_figure(rows), offsets):
        assert bad_unit_labels(fig) == []
        assert overlapping_texts(fig) == []
        assert clipped_texts(fig) == []
