"""Risk models of known behaviour for the planning tests: Gaussian offsets whatever the
command, with or without a motion memory and a training support."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from tdcr_mdn.models.actuation import ActuationEnsemble, ActuationMDN
from tdcr_mdn.planning.risk import RiskModel
from tdcr_mdn.robot import TendonRobot


def gaussian_actuation(
    sigma: float, mean: float = 0.0, robot_config=None, memory_width: float | None = None
) -> ActuationMDN:
    """Offsets ~ N(mean, sigma^2 I) whatever the command: one component, constant; with a
    ``memory_width``, plus ``sigma`` times the motion memory (in [-1, 1]). The tendon count
    is ``robot_config``'s (four without one)."""
    n_tendons = 4 if robot_config is None else len(robot_config["tendons"])
    model = ActuationMDN(
        n_tendons=n_tendons,
        n_components=1,
        width=4,
        depth=1,
        offset_scale=[sigma] * n_tendons,
        robot_config=robot_config,
        memory_width=memory_width,
    )
    with torch.no_grad():
        for head in (model.logits_head, model.means_head, model.tril_head, model.memory_head):
            if head is not None:
                head.weight.zero_()
                head.bias.zero_()
        model.means_head.bias.fill_(mean / sigma)
        if model.memory_head is not None:
            model.memory_head.bias.fill_(1.0)
    return model.eval()


def gaussian_risk(
    robot: TendonRobot,
    sigma: float = 3e-4,
    robot_config: Any = None,
    support: Any = None,
    memory_width: float | None = None,
) -> RiskModel:
    """A :class:`RiskModel` of one Gaussian member (:func:`gaussian_actuation`) for
    ``robot``; ``support``: ``[N, T]`` m training configurations (None: none recorded)."""
    member = gaussian_actuation(sigma, robot_config=robot_config, memory_width=memory_width)
    return RiskModel(ActuationEnsemble([member], support=support), robot)


def save_gaussian_risk(file: Path, robot_config: Any, support: Any, sigma: float = 3e-4) -> Path:
    """:func:`gaussian_risk`'s model written where ``tdcr-train-risk`` would write one."""
    member = gaussian_actuation(sigma, robot_config=robot_config)
    return ActuationEnsemble([member], support=np.asarray(support)).save(file)
