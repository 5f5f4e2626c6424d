"""The robot demo's figure: labels in mm that neither overlap nor leave the figure."""

from __future__ import annotations

import torch

from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.figures import shapes_figure
from tests.helpers.figures import bad_unit_labels, clipped_texts, overlapping_texts


def test_shapes_figure_labels_fit(reference_robot: TendonRobot) -> None:
    d = torch.tensor([[0.0, 0.0, 0.0, 0.0], [0.01, 0.0, 0.0, 0.0]], dtype=torch.float64)
    solution = reference_robot.solve_displacements(d)
    labels = ["d = (0, 0, 0, 0) mm", "d = (10, 0, 0, 0) mm"]
    fig = shapes_figure(reference_robot, solution, labels, "Cosserat shapes, gravity on")
    assert (bad_unit_labels(fig), clipped_texts(fig), overlapping_texts(fig)) == ([], [], [])
    assert fig.axes[0].get_zlabel() == "z [mm]"
