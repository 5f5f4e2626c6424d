"""``tdcr-demo``: shapes of a few displacement configurations, with gravity, as a figure.

Writes ``reports/robot_demo.png`` (3-D backbones with their separator disks) and
``reports/robot_demo.json`` (tip positions, tensions, convergence).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig

from tdcr_mdn.cli import CONF_DIR, register_configs
from tdcr_mdn.headline import write_record
from tdcr_mdn.io import atomic_savefig
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.config import RobotSpec
from tdcr_mdn.robot.figures import DEMO_HEADLINE, shapes_figure
from tdcr_mdn.threads import compute_threads

# the schemas of the config groups this app composes
register_configs(robot=RobotSpec)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Solve ``cfg.configurations_mm`` with the configured robot and write the figure."""
    with compute_threads(cfg.threads):
        robot = TendonRobot.from_config(cfg.robot)
        d_mm = np.asarray(cfg.configurations_mm, dtype=np.float64)
        if d_mm.ndim != 2 or d_mm.shape[1] != robot.n_tendons:
            raise ValueError(
                f"configurations_mm has shape {d_mm.shape}: expected [n, {robot.n_tendons}] "
                f"(one column per tendon)"
            )
        sol = robot.solve_displacements(torch.as_tensor(d_mm * 1e-3))
    converged = sol.converged.cpu().numpy()
    if not converged.all():
        bad = [d_mm[i].tolist() for i in np.flatnonzero(~converged)]
        raise RuntimeError(f"the Cosserat solve did not converge for configurations (mm) {bad}")
    labels = ["d = (" + ", ".join(f"{v:g}" for v in row) + ") mm" for row in d_mm]
    gravity = np.asarray(robot.gravity if robot.gravity is not None else (0.0, 0.0, 0.0))
    fig = shapes_figure(robot, sol, labels, f"Cosserat shapes, gravity {gravity.tolist()} m/s²")
    figure = atomic_savefig(fig, Path(cfg.figure), dpi=130)
    summary = {
        "configurations_mm": d_mm.tolist(),
        "tip_positions_m": sol.positions[:, -1].cpu().numpy().tolist(),
        "tensions_N": sol.tensions.cpu().numpy().tolist(),
        "residual": sol.residual.cpu().numpy().tolist(),
        "converged": converged.tolist(),
    }
    write_record(cfg.summary, summary, DEMO_HEADLINE)
    print(f"written {figure} and {cfg.summary}")
    return summary


@hydra.main(config_path=str(CONF_DIR), config_name="demo", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Console script ``tdcr-demo``."""
    run(cfg)


if __name__ == "__main__":
    main()
