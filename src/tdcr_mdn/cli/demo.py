"""``tdcr-demo``: shapes of a few displacement configurations, with gravity, as a figure.

Writes ``reports/robot_demo.png`` (3-D backbones with their separator disks) and
``reports/robot_demo.json`` (tip positions, tensions, convergence).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig

from tdcr_mdn.cli import CONF_DIR
from tdcr_mdn.io import atomic_savefig, atomic_write_json
from tdcr_mdn.plotting import equal_axes_3d


def draw_shapes(robot: Any, sol: Any, labels: list[str], title: str) -> Any:
    """3-D figure of solved backbones (lines) and their disks (circles), base frame, mm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    positions = sol.positions.detach().cpu().numpy() * 1e3
    disk_p, disk_R = (t.detach().cpu().numpy() for t in robot.disk_poses(sol))
    disk_p = disk_p * 1e3
    phi = np.linspace(0.0, 2.0 * np.pi, 40)
    circle = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=-1)  # [40, 3]
    circle *= robot.disk_radius * 1e3

    fig = plt.figure(figsize=(8.0, 7.0))
    ax = fig.add_subplot(projection="3d")
    colors = plt.get_cmap("tab10")(np.arange(len(labels)) % 10)
    for b, label in enumerate(labels):
        ax.plot(*positions[b].T, color=colors[b], lw=2.0, label=label)
        rims = disk_p[b][:, None, :] + np.einsum("dij,cj->dci", disk_R[b], circle)
        for rim in rims:
            ax.plot(*rim.T, color=colors[b], lw=0.8, alpha=0.8)
    ax.scatter([0], [0], [0], color="k", marker="s", s=30, label="base")
    all_pts = np.concatenate([positions.reshape(-1, 3), disk_p.reshape(-1, 3)])
    equal_axes_3d(ax, all_pts, margin=robot.disk_radius * 1e3)
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return fig


def run(cfg: DictConfig) -> dict[str, Any]:
    """Solve ``cfg.configurations_mm`` with the configured robot and write the figure."""
    import torch

    from tdcr_mdn.robot import TendonRobot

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
    fig = draw_shapes(robot, sol, labels, f"Cosserat shapes, gravity {gravity.tolist()} m/s²")
    figure = atomic_savefig(fig, Path(cfg.figure), dpi=130)
    summary = {
        "configurations_mm": d_mm.tolist(),
        "tip_positions_m": sol.positions[:, -1].cpu().numpy().tolist(),
        "tensions_N": sol.tensions.cpu().numpy().tolist(),
        "residual": sol.residual.cpu().numpy().tolist(),
        "converged": converged.tolist(),
    }
    atomic_write_json(cfg.summary, summary)
    print(f"written {figure} and {cfg.summary}")
    return summary


@hydra.main(config_path=str(CONF_DIR), config_name="demo", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
