"""Planning figures: scenes in mm with titles that fit, offline HTML light enough to open in
seconds, summary axes that hold their values, stale figures of removed tasks deleted."""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.planning.cache import write_task_record
from tdcr_mdn.planning.figures import (
    PLOTLY_JS,
    decimated_mesh,
    scene_figure,
    scene_plotly,
    summary_figure,
    task_figure_files,
    write_scene_html,
)
from tdcr_mdn.planning.pipeline import run_tasks
from tdcr_mdn.planning.study import study_figure
from tdcr_mdn.planning.tasks import Task
from tdcr_mdn.plotting import figure_manifest
from tests.helpers.figures import bad_unit_labels, clipped_texts, overlapping_texts

# a long scene title, as task_figures writes it
TITLE = (
    "task001, cavity: point bound / P_robot of each trajectory\n"
    "PRM (initial) 3.53e-05 / 0, Bayesian optimisation 3.53e-05 / 0, random search "
    "3.53e-05 / 0, exhaustive candidates 3.53e-05 / 0"
)


def _backbones(n_waypoints: int = 20, n_nodes: int = 15) -> np.ndarray:
    """``[N, S, 3]`` m: straight backbones from the base, bending along the waypoints."""
    s = np.linspace(0.0, 0.12, n_nodes)
    bend = np.linspace(-0.5, 0.5, n_waypoints)[:, None]
    return np.stack([bend * s, 0.2 * bend * s, np.broadcast_to(s, (n_waypoints, n_nodes))], -1)


def _mixtures(n_waypoints: int, k: int, seed: int = 0) -> GaussianMixture:
    """``k`` components of about 3 mm around the tips of :func:`_backbones`."""
    rng = np.random.default_rng(seed)
    tips = _backbones(n_waypoints)[:, -1]
    means = tips[:, None] + rng.normal(scale=0.004, size=(n_waypoints, k, 3))
    factors = torch.eye(3, dtype=torch.float64).expand(n_waypoints, k, 3, 3) / 0.003
    weights = torch.from_numpy(rng.dirichlet(np.full(k, 5.0), size=n_waypoints))
    return GaussianMixture(weights, torch.from_numpy(means), factors.clone())


def test_scene_png_in_mm_with_a_title_that_fits(cavity_env) -> None:
    backbones = {"initial": _backbones(), "bo": _backbones() * 1.01}
    fig = scene_figure(cavity_env, backbones, _mixtures(20, 3), title=TITLE)
    try:
        assert clipped_texts(fig) == []
        assert bad_unit_labels(fig) == []
        assert [fig.axes[0].get_xlabel(), fig.axes[0].get_zlabel()] == ["x [mm]", "z [mm]"]
        assert fig.axes[0].get_zlim()[1] > 100  # the 120 mm robot, drawn in mm
        assert fig.axes[0].get_title().count("\n") >= 3  # wrapped, and the ellipsoids named
    finally:
        plt.close(fig)


def test_scene_html_works_offline_and_is_light(cavity_env, tmp_path: Path) -> None:
    """20 waypoints x 9 components x 2 trajectories (the 361 surfaces of before): two
    ellipsoid meshes, one environment mesh, plotly.js from the file beside the page."""
    backbones = {"initial": _backbones(), "bo": _backbones() * 1.01}
    mixtures = {name: _mixtures(20, 9, seed=i) for i, name in enumerate(backbones)}
    fig = scene_plotly(cavity_env, backbones, mixtures, title=TITLE)
    kinds = [trace.type for trace in fig.data]
    assert kinds.count("mesh3d") == 3 and "surface" not in kinds and len(kinds) <= 10
    assert fig.layout.scene.xaxis.title.text == "x [mm]"
    html_file = tmp_path / "task001_scene.html"
    files = write_scene_html(fig, html_file, "directory")
    assert files == [html_file, tmp_path / PLOTLY_JS]
    html = html_file.read_text(encoding="utf-8")
    sources = re.findall(r"<script[^>]*\bsrc=\"([^\"]+)\"", html)
    assert sources == [PLOTLY_JS]
    assert not re.search(r"src=[\"']?(https?:)?//", html)
    assert html_file.stat().st_size < 1_200_000  # 358 surfaces of before: 2.24 MB, now 1.0 MB
    assert "Plotly" in (tmp_path / PLOTLY_JS).read_text(encoding="utf-8")[:5000]
    mtime = (tmp_path / PLOTLY_JS).stat().st_mtime_ns
    write_scene_html(fig, tmp_path / "task002_scene.html", "directory")
    assert (tmp_path / PLOTLY_JS).stat().st_mtime_ns == mtime  # written once per folder
    embedded = write_scene_html(fig, tmp_path / "embedded.html", True)
    assert embedded == [tmp_path / "embedded.html"]
    assert "<script src" not in embedded[0].read_text(encoding="utf-8")


def test_large_meshes_are_decimated(cavity_env) -> None:
    v, f = decimated_mesh(cavity_env.vertices, cavity_env.faces, 1000)
    assert 0 < len(f) <= 1000 and v.shape[1] == 3 and f.max() < len(v)
    same = decimated_mesh(cavity_env.vertices, cavity_env.faces, 10**6)
    assert same[1] is cavity_env.faces
    with pytest.raises(ValueError, match="max_mesh_faces=2"):
        decimated_mesh(cavity_env.vertices, cavity_env.faces, 2)


def _record(name: str, point_bound: float, p_robot: float, rate: float) -> dict:
    trajectories = {
        m: {"point_bound": point_bound * (1 + i), "p_robot": {"p": p_robot * (1 + i)}}
        for i, m in enumerate(("initial", "bo", "random", "exhaustive"))
    }
    rollouts = {m: {"p": rate} for m in ("initial", "bo")}
    return {"task": {"name": name}, "solved": True, "trajectories": trajectories,
            "rollouts": rollouts}  # fmt: skip


def _bar_heights(ax) -> np.ndarray:
    heights = np.array([p.get_height() for p in ax.patches])
    return heights[np.isfinite(heights)]


def test_summary_axes_hold_every_value_and_the_legend_no_bar() -> None:
    records = [_record(f"task{i:03d}", 10.0 ** -(i + 2), 0.02 * i, 0.01 * i) for i in range(5)]
    fig = summary_figure(records)
    try:
        for ax in fig.axes:
            heights = _bar_heights(ax)
            lo, hi = ax.get_ylim()
            assert lo <= heights.min() and heights.max() <= hi, ax.get_ylabel()
            assert hi <= 1.2 * heights.max() or ax.get_yscale() == "log"
            assert ax.get_legend() is None
        assert fig.axes[0].get_yscale() == "log" and fig.axes[1].get_ylim()[0] == 0.0
        assert len(fig.legends) == 1
        assert overlapping_texts(fig) == [] and clipped_texts(fig) == []
    finally:
        plt.close(fig)


def test_study_axes_hold_their_values_and_rates_are_not_negative() -> None:
    def row(p: float, rate: float | None) -> dict:
        simulated = None if rate is None else {"pooled": {"p": rate}}
        return {"point_bound": {"mean": 1.9e-3 - p}, "p_robot": {"mean": p},
                "simulated": simulated}  # fmt: skip

    table = {"initial": row(6e-3, 0.0), "bo": row(1e-4, 0.0), "random": row(2e-4, None)}
    summary = {"objective": "p_robot", "environments": {"cavity": {"table": table}}}
    fig = study_figure(summary)
    try:
        for ax in fig.axes:
            lo, hi = ax.get_ylim()
            heights = _bar_heights(ax)
            assert lo <= heights.min() and heights.max() <= hi
        assert fig.axes[2].get_ylim() == (0.0, 1.0)  # rates of 0: from 0, not -0.04
        assert all(ax.get_xlim() == (-0.5, 0.5) for ax in fig.axes)  # the one environment
        assert clipped_texts(fig) == []
    finally:
        plt.close(fig)


def test_a_task_set_deletes_the_files_of_tasks_it_no_longer_has(tmp_path: Path) -> None:
    """Two solved tasks (reused from the cache, figures already drawn), then one: the other's
    figures and record go; a file nobody listed stays."""
    out, cache = tmp_path / "plan", tmp_path / "cache"
    tasks = [Task(f"task00{i}", np.zeros(2), np.ones(2)) for i in range(2)]
    for task in tasks:
        write_task_record(cache, task, "key", _record(task.name, 1e-3, 0.01, 0.0))
        for file in task_figure_files(out, task.name):
            file.parent.mkdir(parents=True, exist_ok=True)
            file.write_bytes(b"drawn before")
    (out / PLOTLY_JS).write_text("plotly")
    (out / "notes.txt").write_text("mine")
    ctx = SimpleNamespace(env=SimpleNamespace(name="toy"), predict=None, robot=None)  # reused
    run_tasks(tasks, ["key", "key"], ctx, out, cache, {"enabled": True})
    listed = set(_manifest_files(out))
    assert {"summary.png", "tasks.json", "tasks/task001.json", "task001_scene.html"} <= listed
    assert PLOTLY_JS in listed and "notes.txt" not in listed

    run_tasks(tasks[:1], ["key"], ctx, out, cache, {"enabled": True})
    assert not any(out.glob("task001*")) and not (out / "tasks" / "task001.json").exists()
    assert all(f.is_file() for f in task_figure_files(out, "task000"))
    assert (out / "notes.txt").is_file() and (out / PLOTLY_JS).is_file()


def _manifest_files(folder: Path) -> list[str]:
    return json.loads(figure_manifest(folder, "plan").read_text())["files"]
