"""A task's run (params, metrics, curves) and the plan's report from task records."""

import pytest

from tdcr_mdn.planning.report import (
    plan_summary,
    summarize,
    task_curves,
    task_metrics,
    task_params,
)

TASK = {"name": "task000", "start": [0.0, 0.1234567891234, 0.0], "goal": [0.01, 0.02, 0.03]}
UNSOLVED = {
    "task": TASK,
    "solved": False,
    "planning": {"status": "Timeout", "time_s": 10.0, "roadmap_vertices": 120},
}


def _trajectory(bound: float, history: list[float] | None = None, **extra) -> dict:
    out = {"waypoints": [[0.0] * 3] * 4, "waypoint_bounds": [bound / 4] * 4, "bound": bound}
    if history is not None:
        out.update(history=history, n_evaluations=len(history) - 1, time_s=1.5, **extra)
    return out


def _check(ratio: float | None) -> dict:
    return {
        "bound": [0.1, 0.2],
        "estimate": [0.05, 0.0],
        "violations": 0,
        "ratio_median": ratio,
        "ratio_min": ratio,
        "trajectory_ratio": 2.0,
        "trajectory_estimate": 0.05,
    }


def _rollout(rate: float) -> dict:
    return {
        "collision_rate": rate,
        "interior_collision_rate": rate / 2,
        "endpoint_collision_rate": 0.0,
        "n_rollouts": 3,
        "unconverged": 1,
    }


SOLVED = {
    "task": TASK,
    "solved": True,
    "planning": {"status": "Exact solution", "time_s": 0.5, "roadmap_vertices": 80},
    "bound_ms_per_config": 2.5,
    "trajectories": {
        "initial": _trajectory(0.4),
        "bo": _trajectory(0.1, [0.4, 0.2, 0.1]),
        "random": _trajectory(0.3, [0.4, 0.4, 0.3]),
    },
    "monte_carlo": {"initial": _check(None), "bo": _check(2.0)},
    "rollouts": {"initial": _rollout(0.5), "bo": _rollout(0.25)},
}


def test_metrics_of_an_unsolved_task():
    assert task_metrics(UNSOLVED) == {
        "plan/solved": 0.0,
        "plan/planning_time_s": 10.0,
        "plan/roadmap_vertices": 120,
    }
    assert task_curves(UNSOLVED) == []


def test_metrics_of_a_solved_task():
    m = task_metrics(SOLVED)
    assert m["plan/solved"] == 1.0 and m["plan/n_waypoints"] == 4
    assert m["plan/bound_ms_per_config"] == 2.5
    assert [m[f"plan/collision_bound/{t}"] for t in ("initial", "bo", "random")] == [
        0.4,
        0.1,
        0.3,
    ]
    assert m["plan/optimization_time_s/bo"] == 1.5 and m["plan/n_evaluations/random"] == 2
    # None (no Monte Carlo hit) is left out, the other check fields are kept
    assert "plan/monte_carlo/initial/ratio_median" not in m
    assert m["plan/monte_carlo/bo/ratio_median"] == 2.0
    assert m["plan/monte_carlo/initial/trajectory_estimate"] == 0.05
    assert m["plan/collision_rate/bo"] == 0.25 and m["plan/interior_collision_rate/bo"] == 0.125
    assert m["plan/unconverged/initial"] == 1
    assert all(key.startswith("plan/") for key in m)
    assert len(m) == 3 + 2 + 3 + 4 + (3 + 5) + 3 * 2


def test_params_and_curves_of_a_task():
    params = task_params(SOLVED)
    assert params == {
        "task": "task000",
        "start": [0.0, 0.123456789, 0.0],
        "goal": [0.01, 0.02, 0.03],
        "planning_status": "Exact solution",
    }
    curves = task_curves(SOLVED)
    assert [c for c in curves if c[0] == "plan/bound_history/bo"] == [
        ("plan/bound_history/bo", 0.4, 0),
        ("plan/bound_history/bo", 0.2, 1),
        ("plan/bound_history/bo", 0.1, 2),
    ]
    assert len(curves) == 6


class _Env:
    name = "cavity"
    n_triangles = 6000


class _Network:
    n_components = 3


def test_plan_summary_adds_what_the_plan_ran_on():
    summary = plan_summary([SOLVED, UNSOLVED], _Env(), _Network(), "m.pt", 1, "abc", 12.0)
    assert summary["n_tasks"] == 2 and summary["tasks_solved"] == 1
    assert summary["success_rate"] == 0.5
    assert summary["bound"]["bo"]["mean"] == pytest.approx(0.1)
    assert summary["bo_vs_random"]["bo_lower"] == 1
    assert summary["collision_rate"]["bo"]["mean"] == 0.25
    assert {k: summary[k] for k in ("env", "env_triangles", "model_uri", "n_components")} == {
        "env": "cavity",
        "env_triangles": 6000,
        "model_uri": "m.pt",
        "n_components": 3,
    }
    assert (summary["skipped_finished"], summary["plan_key"], summary["wall_s"]) == (1, "abc", 12.0)
    assert set(summary) - {"env", "env_triangles", "model_uri", "n_components"} - {
        "skipped_finished",
        "plan_key",
        "wall_s",
    } == set(summarize([SOLVED]))
