"""A task's run (params, metrics, curves) and the plan's report from task records."""

import numpy as np
import pytest

from tdcr_mdn.planning.report import (
    plan_summary,
    summarize,
    task_curves,
    task_metrics,
    task_params,
)
from tdcr_mdn.planning.validation import MonteCarloCheck

TASK = {"name": "task000", "start": [0.0, 0.1234567891234, 0.0], "goal": [0.01, 0.02, 0.03]}
UNSOLVED = {
    "task": TASK,
    "solved": False,
    "planning": {"status": "Timeout", "time_s": 10.0, "roadmap_vertices": 120},
}


def _trajectory(bound: float, history: list[float] | None = None, **extra) -> dict:
    out = {
        "waypoints": [[0.0] * 3] * 4,
        "waypoint_point_bounds": [bound / 4] * 4,
        "point_bound": bound,
        "point_bound_sum": min(1.0, 1.1 * bound),
    }
    if history is not None:
        out.update(point_bound_history=history, n_evaluations=len(history) - 1, time_s=1.5)
        out.update(extra)
    return out


def _check(hits: list[int], importance: list[float | None]) -> dict:
    """A Monte Carlo check record of two waypoints (bounds 0.01 and 2e-4, 1000 points)."""
    check = MonteCarloCheck(
        np.array([0.01, 2e-4]),
        np.array(hits),
        1000,
        0.05,
        np.array([np.nan if v is None else v for v in importance]),
        np.array([np.nan if v is None else 1e-4 for v in importance]),
        1000,
    )
    return check.to_dict()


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
    "point_bound_ms_per_config": 2.5,
    "trajectories": {
        "initial": _trajectory(0.4),
        "bo": _trajectory(0.1, [0.4, 0.2, 0.1]),
        "random": _trajectory(0.3, [0.4, 0.4, 0.3]),
    },
    "monte_carlo": {"initial": _check([30, 0], [None, None]), "bo": _check([9, 1], [None, 1e-3])},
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
    assert m["plan/point_bound_ms_per_config"] == 2.5
    assert [m[f"plan/point_bound/{t}"] for t in ("initial", "bo", "random")] == [
        0.4,
        0.1,
        0.3,
    ]
    assert m["plan/point_bound_sum/bo"] == pytest.approx(0.11)
    assert m["plan/optimization_time_s/bo"] == 1.5 and m["plan/n_evaluations/random"] == 2
    # No importance-sampled waypoint: no importance p-value
    assert "plan/monte_carlo/initial/importance_p_value" not in m
    assert m["plan/monte_carlo/initial/binomial_p_value"] < 1e-6  # 30 hits where 10 allowed
    assert m["plan/monte_carlo/bo/importance_p_value"] < 1e-6  # 1e-3 +- 1e-4 against 2e-4
    assert m["plan/monte_carlo/initial/waypoint_violations"] == 1
    assert m["plan/monte_carlo/bo/importance_violations"] == 1
    assert m["plan/monte_carlo/initial/trajectory_estimate"] == pytest.approx(0.03)
    assert m["plan/collision_rate/bo"] == 0.25 and m["plan/interior_collision_rate/bo"] == 0.125
    assert m["plan/unconverged/initial"] == 1
    assert all(key.startswith("plan/") for key in m)
    assert len(m) == 3 + 2 + 2 * 3 + 4 + (4 + 5) + 3 * 2
    assert not any("collision_bound" in key for key in m)


def test_params_and_curves_of_a_task():
    params = task_params(SOLVED)
    assert params == {
        "task": "task000",
        "start": [0.0, 0.123456789, 0.0],
        "goal": [0.01, 0.02, 0.03],
        "planning_status": "Exact solution",
    }
    curves = task_curves(SOLVED)
    assert [c for c in curves if c[0] == "plan/point_bound_history/bo"] == [
        ("plan/point_bound_history/bo", 0.4, 0),
        ("plan/point_bound_history/bo", 0.2, 1),
        ("plan/point_bound_history/bo", 0.1, 2),
    ]
    assert len(curves) == 6


class _Env:
    name = "cavity"
    n_triangles = 6000


class _Network:
    n_components = 3


def test_summary_pools_the_monte_carlo_checks_per_trajectory_and_over_all():
    mc = summarize([SOLVED, UNSOLVED])["monte_carlo"]
    assert set(mc) == {"initial", "bo", "all"}
    assert mc["initial"]["binomial"]["hits"] == 30 and mc["all"]["binomial"]["hits"] == 40
    assert mc["all"]["binomial"]["expected_hits"] == pytest.approx(2 * 1000 * (0.01 + 2e-4))
    assert mc["all"]["waypoints"] == 4 and mc["all"]["importance_waypoints"] == 1
    assert mc["all"]["trajectories"] == 2
    assert mc["all"]["trajectories_rejected"] == {"binomial": 1, "importance": 1}
    assert mc["bo"]["binomial"]["rejected"] is False and mc["all"]["alpha"] == 0.05


def test_plan_summary_adds_what_the_plan_ran_on():
    summary = plan_summary([SOLVED, UNSOLVED], _Env(), _Network(), "m.pt", 1, "abc", 12.0)
    assert summary["n_tasks"] == 2 and summary["tasks_solved"] == 1
    assert summary["success_rate"] == 0.5
    assert summary["point_bound"]["bo"]["mean"] == pytest.approx(0.1)
    assert summary["point_bound_sum"]["bo"]["mean"] == pytest.approx(0.11)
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
