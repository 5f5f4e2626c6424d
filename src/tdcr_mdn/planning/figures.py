"""Planning figures: the point-bound-versus-iteration curve and the 3-D scene.

"Point bound" is the paper's bound on the probability that a point drawn from a
waypoint's predicted mixture lies outside free space, along a trajectory in the paper's
form ``1 - prod(1 - p_t)``; it is not the robot's collision probability.

The scene shows the environment mesh, the robot's nominal backbone at every waypoint of
a trajectory (the simulated robot without hysteresis), and the predicted mixtures'
ellipsoids (``n_std`` standard deviations) at the waypoints. Matplotlib gives a PNG
(mesh cropped to the region the robot uses, so the view is not a wall); plotly gives an
interactive figure with the whole mesh, every trajectory toggled from the legend.
:func:`task_figures` writes a solved task's figures, :func:`write_summary_figure` the
task set's.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import plotly.graph_objects as go
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from scipy.spatial import cKDTree

from tdcr_mdn.io import atomic_savefig, atomic_write_text
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.plotting import equal_axes_3d

COLORS = {"initial": "#7f7f7f", "bo": "#1f77b4", "random": "#ff7f0e", "exhaustive": "#2ca02c"}
LABELS = {
    "initial": "PRM (initial)",
    "bo": "Bayesian optimisation",
    "random": "random search",
    "exhaustive": "exhaustive candidates",
}
OBJECTIVE_LABELS = {
    "point_bound": r"trajectory point bound $1 - \prod_t (1 - p_t)$",
    "p_robot": r"$P_\mathrm{robot}$ (optimiser's common random numbers)",
}


def objective_history_figure(
    histories: Mapping[str, Sequence[float]], objective: str = "point_bound", title: str = ""
) -> Any:
    """The optimised objective (``point_bound``: the paper form; ``p_robot``) after each
    iteration, one line per method. Returns a matplotlib Figure."""
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    positive = True
    for name, history in histories.items():
        h = np.asarray(history, dtype=np.float64)
        positive &= bool((h > 0).all())
        ax.plot(np.arange(len(h)), h, color=COLORS.get(name), label=LABELS.get(name, name), lw=1.8)
    if positive:
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel(OBJECTIVE_LABELS.get(objective, objective))
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def ellipsoid_grid(
    mean: np.ndarray, covariance: np.ndarray, n_std: float = 2.0, resolution: int = 12
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface grid of the ellipsoid ``(x - mu)^T Sigma^-1 (x - mu) = n_std^2``.

    ``mean [3]`` m, ``covariance [3, 3]`` m^2 -> ``x, y, z`` each ``[resolution, resolution]``.
    """
    vals, vecs = np.linalg.eigh(np.asarray(covariance, dtype=np.float64))
    radii = n_std * np.sqrt(np.clip(vals, 0.0, None))
    u = np.linspace(0.0, 2 * np.pi, resolution)
    v = np.linspace(0.0, np.pi, resolution)
    sphere = np.stack(
        [
            np.outer(np.cos(u), np.sin(v)),
            np.outer(np.sin(u), np.sin(v)),
            np.outer(np.ones_like(u), np.cos(v)),
        ],
        axis=-1,
    )
    points = (sphere * radii) @ vecs.T + mean
    return points[..., 0], points[..., 1], points[..., 2]


def _mixture_numpy(gmm: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(weights [B, K], means [B, K, 3], covariances [B, K, 3, 3])`` float64."""

    def arr(x: Any) -> np.ndarray:
        return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x, np.float64)

    return arr(gmm.weights), arr(gmm.means), arr(gmm.covariances())


def _crop_faces(env: Environment, points: np.ndarray, margin: float, max_faces: int) -> np.ndarray:
    """Indices of the faces whose centroid is within ``margin`` of a drawn point (the
    obstacles and the stretch of wall the robot comes near), at most ``max_faces``."""
    centroids = env.triangles.mean(axis=1)
    near, _ = cKDTree(points).query(centroids, distance_upper_bound=margin)
    index = np.flatnonzero(np.isfinite(near))
    if len(index) > max_faces:
        index = index[np.linspace(0, len(index) - 1, max_faces).astype(np.int64)]
    return index


def scene_figure(
    env: Environment,
    backbones: Mapping[str, np.ndarray],
    gmm: Any = None,
    *,
    mixture_trajectory: str = "bo",
    n_std: float = 2.0,
    min_weight: float = 0.02,
    margin: float = 0.04,
    max_faces: int = 6000,
    title: str = "",
) -> Any:
    """Matplotlib 3-D scene (PNG). Returns a Figure.

    Args:
        env: the environment.
        backbones: trajectory name -> ``[N, S, 3]`` m nominal backbones at its waypoints.
        gmm: the mixtures at the waypoints of ``mixture_trajectory`` (batch ``N``), or None.
        mixture_trajectory: label of the trajectory the mixtures belong to.
        n_std: ellipsoid size in standard deviations.
        min_weight: components lighter than this are not drawn.
        margin: only mesh faces within this of the drawn geometry are drawn, m.
        max_faces: at most this many mesh faces are drawn.
        title: figure title.
    """
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    pts = [b.reshape(-1, 3) for b in backbones.values()]
    if gmm is not None:
        w, mu, cov = _mixture_numpy(gmm)
        pts.append(mu.reshape(-1, 3))
    allpts = np.concatenate(pts)
    allpts = allpts[np.isfinite(allpts).all(axis=1)]
    faces = _crop_faces(env, allpts, margin, max_faces)
    if len(faces):
        ax.add_collection3d(
            Poly3DCollection(
                env.triangles[faces],
                facecolor="#c8864b",
                edgecolor="#8c5a2b",
                linewidth=0.1,
                alpha=0.3,
            )
        )
    for name, b in backbones.items():
        color = COLORS.get(name, "k")
        for i, line in enumerate(b):
            ax.plot(
                *line.T,
                color=color,
                lw=0.9,
                alpha=0.7,
                label=LABELS.get(name, name) if i == 0 else None,
            )
        ax.plot(*b[:, -1].T, color=color, lw=2.0, ls="--")
    if gmm is not None:
        cmap = plt.get_cmap("viridis")
        n = len(w)
        for t in range(n):
            for k in range(w.shape[1]):
                if w[t, k] < min_weight:
                    continue
                x, y, z = ellipsoid_grid(mu[t, k], cov[t, k], n_std, resolution=10)
                ax.plot_surface(x, y, z, color=cmap(t / max(n - 1, 1)), alpha=0.25, linewidth=0)
    equal_axes_3d(ax, allpts, margin=0.01, unit="m")
    label = LABELS.get(mixture_trajectory, mixture_trajectory)
    suffix = f"; ellipsoids ({n_std:g} sd) of the {label} mixtures" if gmm is not None else ""
    ax.set_title(title + suffix, fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


def scene_plotly(
    env: Environment,
    backbones: Mapping[str, np.ndarray],
    mixtures: Mapping[str, Any] | None = None,
    *,
    n_std: float = 2.0,
    min_weight: float = 0.02,
    title: str = "",
) -> Any:
    """Interactive plotly scene: whole mesh, backbones and ellipsoids per trajectory.

    Args:
        env: the environment.
        backbones: trajectory name -> ``[N, S, 3]`` m nominal backbones.
        mixtures: trajectory name -> mixtures at its waypoints (batch ``N``); each
            trajectory's ellipsoids form one legend group with its backbones.
        n_std: ellipsoid size in standard deviations.
        min_weight: components lighter than this are not drawn.
        title: figure title.

    Returns:
        a ``plotly.graph_objects.Figure`` (write it with ``to_html``).
    """
    traces: list[Any] = [_mesh_trace(env)]
    for name, b in backbones.items():
        traces += _backbone_traces(name, b)
    for name, gmm in (mixtures or {}).items():
        traces += _ellipsoid_traces(name, gmm, n_std, min_weight)
    fig = go.Figure(traces)
    fig.update_layout(
        title=title,
        scene={"aspectmode": "data", "xaxis_title": "x [m]", "yaxis_title": "y [m]",
               "zaxis_title": "z [m]"},
        legend={"itemsizing": "constant"},
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
    )  # fmt: skip
    return fig


def _mesh_trace(env: Environment) -> Any:
    v, f = env.vertices, env.faces
    return go.Mesh3d(
        x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2],
        color="#d9b38c", opacity=0.2, name=f"environment ({env.name})", showlegend=True,
        hoverinfo="skip",
    )  # fmt: skip


def _backbone_traces(name: str, backbones: np.ndarray) -> list[Any]:
    """The backbones ``[N, S, 3]`` m as one broken line, and the tip path."""
    color = COLORS.get(name, "black")
    label = LABELS.get(name, name)
    xs, ys, zs = [], [], []
    for line in backbones:
        xs += [*line[:, 0], None]
        ys += [*line[:, 1], None]
        zs += [*line[:, 2], None]
    tip = backbones[:, -1]
    return [
        go.Scatter3d(
            x=xs, y=ys, z=zs, mode="lines", line={"color": color, "width": 3},
            name=f"{label}: backbones", legendgroup=name,
        ),
        go.Scatter3d(
            x=tip[:, 0], y=tip[:, 1], z=tip[:, 2], mode="lines+markers",
            line={"color": color, "width": 6, "dash": "dash"}, marker={"size": 3},
            name=f"{label}: tip path", legendgroup=name,
        ),
    ]  # fmt: skip


def _ellipsoid_traces(name: str, gmm: Any, n_std: float, min_weight: float) -> list[Any]:
    """One surface per component of weight ``>= min_weight`` at each waypoint."""
    w, mu, cov = _mixture_numpy(gmm)
    traces: list[Any] = []
    for t in range(len(w)):
        for k in range(w.shape[1]):
            if w[t, k] < min_weight:
                continue
            x, y, z = ellipsoid_grid(mu[t, k], cov[t, k], n_std, resolution=10)
            traces.append(
                go.Surface(
                    x=x, y=y, z=z, opacity=0.3, showscale=False,
                    surfacecolor=np.full_like(x, t / max(len(w) - 1, 1)),
                    colorscale="Viridis", cmin=0.0, cmax=1.0,
                    name=f"{LABELS.get(name, name)}: ellipsoids ({n_std:g} sd)",
                    legendgroup=f"{name}-mixtures", showlegend=not traces,
                    hovertext=f"waypoint {t}, component {k}, weight {w[t, k]:.2f}",
                    hoverinfo="text",
                )
            )  # fmt: skip
    return traces


def summary_figure(records: Sequence[Mapping[str, Any]]) -> Any:
    """Per solved task and trajectory (initial and each method's seed 0): the trajectory
    point bound (paper form), ``P_robot`` and the simulated robot's collision rate."""
    solved = [r for r in records if r.get("solved")]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    x = np.arange(len(solved))
    names = [r["task"]["name"] for r in solved]
    trajectories = [n for n in COLORS if any(n in r["trajectories"] for r in solved)]
    width = 0.8 / max(len(trajectories), 1)
    panels = (
        (r"trajectory point bound $1 - \prod_t (1 - p_t)$", "point_bound", True),
        (r"$P_\mathrm{robot}$ (risk model)", "p_robot", False),
        ("simulated-robot collision rate", "simulated", False),
    )
    for ax, (label, value, log_scale) in zip(axes, panels, strict=True):
        for j, name in enumerate(trajectories):
            values = [_summary_value(r, name, value) for r in solved]
            offset = (j - (len(trajectories) - 1) / 2) * width
            ax.bar(x + offset, values, width=width, color=COLORS[name], label=LABELS[name])
        ax.set_ylabel(label)
        if log_scale:
            ax.set_yscale("log")
        else:
            ax.set_ylim(0, 1)
        ax.set_xticks(x, names, rotation=90, fontsize=7)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def _summary_value(record: Mapping[str, Any], name: str, quantity: str) -> float:
    """A trajectory's ``point_bound``, ``p_robot`` or ``simulated`` rate (NaN: absent)."""
    if name not in record["trajectories"]:
        return float("nan")
    if quantity == "simulated":
        return float(record.get("rollouts", {}).get(name, {}).get("p", np.nan))
    value = record["trajectories"][name][quantity]
    return float(value["p"] if quantity == "p_robot" else value)


# ---------------------------------------------------------------------- files of a plan
FIGURE_SUFFIXES = ("objective.png", "scene.png", "scene.html")


@dataclass
class FigureSettings:
    """A plan's figures (``figures:`` of ``conf/plan.yaml``; registered as the structured
    config ``schema/figures``).

    Attributes:
        enabled: draw the figures of every solved task and the summary figure.
        n_std: ellipsoid size, standard deviations.
        plotlyjs: plotly.js in the HTML files: ``cdn`` (a link, small files), ``true``
            (embedded, offline), or another ``include_plotlyjs`` of plotly's ``to_html``.
    """

    enabled: bool = True
    n_std: float = 2.0
    plotlyjs: Any = "cdn"

    def __post_init__(self) -> None:
        if not self.n_std > 0:
            raise ValueError(f"figures.n_std={self.n_std}: must be > 0 (standard deviations)")
        if not isinstance(self.plotlyjs, str | bool):
            raise ValueError(
                f"figures.plotlyjs={self.plotlyjs!r}: allowed cdn, true, false, directory "
                "or the URL of a plotly.js (see plotly's to_html include_plotlyjs)"
            )


def task_figure_files(out_dir: str | os.PathLike[str], name: str) -> list[Path]:
    """The figure files of task ``name``: ``<name>_objective.png``, ``_scene.png``,
    ``_scene.html``."""
    return [Path(out_dir) / f"{name}_{suffix}" for suffix in FIGURE_SUFFIXES]


def task_figures(
    record: Mapping[str, Any],
    *,
    env: Environment,
    predict: Callable[[np.ndarray], Any],
    robot: Any,
    out_dir: str | os.PathLike[str],
    n_std: float = 2.0,
    plotlyjs: str | bool = "cdn",
    redraw: bool = True,
) -> list[Path]:
    """Write a solved task's point-bound-vs-iteration PNG and its 3-D scene (PNG and HTML).

    Args:
        record: the task's record (``tdcr_mdn.planning.pipeline.run_task``), solved.
        env: the environment.
        predict: ``d [B, T] m -> GaussianMixture`` (the model the task was planned with).
        robot: the simulated robot (``TendonRobot``) whose nominal backbones are drawn.
        out_dir: folder of the figures (see :func:`task_figure_files`).
        n_std: ellipsoid size, standard deviations.
        plotlyjs: plotly.js in the HTML file: ``"cdn"`` (a link) or True (embedded).
        redraw: False keeps the files when all of them exist.

    Returns:
        the three files.
    """
    name = record["task"]["name"]
    files = task_figure_files(out_dir, name)
    if not redraw and all(f.is_file() for f in files):
        return files
    traj = record["trajectories"]
    objective = record.get("objective", "point_bound")
    fig = objective_history_figure(
        {m: t["objective_history"] for m, t in traj.items() if "objective_history" in t},
        objective,
        title=f"{name}: optimised objective, {env.name}",
    )
    atomic_savefig(fig, files[0], dpi=120)
    plt.close(fig)
    waypoints = {m: np.asarray(traj[m]["waypoints"]) for m in ("initial", "bo")}
    backbones = {}
    for m, wp in waypoints.items():
        sol = robot.solve_displacements(wp, check_limits=False)
        backbones[m] = sol.positions.detach().cpu().numpy()
    mixtures = {m: predict(wp) for m, wp in waypoints.items()}
    bounds = ", ".join(
        f"{m} {t['point_bound']:.3g} / {t['p_robot']['p']:.3g}" for m, t in traj.items()
    )
    fig = scene_figure(
        env,
        backbones,
        mixtures["bo"],
        n_std=n_std,
        title=f"{name} (point bound / P_robot: {bounds})",
    )
    atomic_savefig(fig, files[1], dpi=120)
    plt.close(fig)
    html = scene_plotly(
        env, backbones, mixtures, n_std=n_std, title=f"{name}: point bound / P_robot {bounds}"
    ).to_html(include_plotlyjs=plotlyjs if isinstance(plotlyjs, str) else bool(plotlyjs))
    atomic_write_text(files[2], html)
    return files


def write_summary_figure(
    records: Sequence[Mapping[str, Any]], file: str | os.PathLike[str]
) -> Path:
    """Write :func:`summary_figure` of the task records to ``file`` (PNG)."""
    fig = summary_figure(records)
    path = atomic_savefig(fig, file, dpi=120)
    plt.close(fig)
    return path
