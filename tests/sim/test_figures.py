"""The capture figure: labels in mm that neither overlap nor leave the figure."""

from __future__ import annotations

from pathlib import Path

from tdcr_mdn.data.split import load_split
from tdcr_mdn.data.toy import write_toy_dataset
from tdcr_mdn.sim.figures import capture_figure
from tests.helpers.figures import bad_unit_labels, clipped_texts, overlapping_texts


def test_capture_figure_labels_fit(tmp_path: Path) -> None:
    split = load_split(write_toy_dataset(tmp_path / "toy", n_train=2, n_test=2) / "test")
    fig = capture_figure(split, 0)
    assert (bad_unit_labels(fig), clipped_texts(fig), overlapping_texts(fig)) == ([], [], [])
    assert fig.axes[0].get_xlabel() == "x [mm]"
