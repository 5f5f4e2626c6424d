"""A task's run (params, metrics, curves) and the plan's report from task records."""

import numpy as np
import pytest
from scipy.stats import wilcoxon

from tdcr_mdn.planning.report import (
    comparisons,
    plan_summary,
    summarize,
    task_curves,
    task_metrics,
    task_params,
    task_started_ms,
)
from tdcr_mdn.planning.stats import RateEstimate
from tdcr_mdn.planning.validation import MonteCarloCheck

TASK = {"name": "task000", "start": [0.0, 0.1234567891234, 0.0], "goal": [0.01, 0.02, 0.03]}
UNSOLVED = {
    "task": TASK,
    "solved": False,
    "objective": "p_robot",
    "planning": {"status": "Timeout", "time_s": 10.0, "roadmap_vertices": 120, "solvable": False},
    "endpoints": {"clearance": [0.004, 0.006], "spread": [0.003, 0.004]},
}


def _rate(k: int, n: int = 100) -> dict:
    return RateEstimate.from_counts(k, n).to_dict()


def _trajectory(bound: float, p_robot: int, history: list[float] | None = None) -> dict:
    out = {
        "waypoints": [[0.0] * 3] * 4,
        "waypoint_point_bounds": [bound / 4] * 4,
        "point_bound": bound,
        "point_bound_sum": min(1.0, 1.1 * bound),
        "p_robot": _rate(p_robot),
    }
    if history is not None:
        out.update(objective_history=history, n_evaluations=len(history) - 1, time_s=1.5)
        out.update(objective="p_robot", seed=0, accepted=[True] * (len(history) - 1))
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


def _rollout(k: int, unconverged: int = 1) -> dict:
    return RateEstimate.from_counts(k, 4, n_unconverged=unconverged).to_dict()


def _seeds(first: dict, p_robots: list[int]) -> list[dict]:
    runs = [{k: v for k, v in first.items() if k != "waypoints"}]
    for s, k in enumerate(p_robots, start=1):
        runs.append({**runs[0], "seed": s, "p_robot": _rate(k)})
    return runs


_BO = _trajectory(0.1, 5, [0.4, 0.2, 0.1])
_RANDOM = _trajectory(0.3, 20, [0.4, 0.4, 0.3])
_EXHAUSTIVE = _trajectory(0.2, 10, [0.4, 0.25, 0.2])
SOLVED = {
    "task": TASK,
    "solved": True,
    "objective": "p_robot",
    "planning": {
        "status": "Exact solution",
        "time_s": 0.5,
        "roadmap_vertices": 80,
        "solvable": True,
    },
    "endpoints": {"clearance": [0.005, 0.004], "spread": [0.002, 0.0045]},
    "point_bound_ms_per_config": 2.5,
    "trajectories": {
        "initial": _trajectory(0.4, 40),
        "bo": _BO,
        "random": _RANDOM,
        "exhaustive": _EXHAUSTIVE,
    },
    "seeds": {
        "bo": _seeds(_BO, [4, 6]),
        "random": _seeds(_RANDOM, [15, 6]),
        "exhaustive": _seeds(_EXHAUSTIVE, [9, 8]),
    },
    "monte_carlo": {"initial": _check([30, 0], [None, None]), "bo": _check([9, 1], [None, 1e-3])},
    "rollouts": {"initial": _rollout(2), "bo": _rollout(1)},
}


def test_metrics_of_an_unsolved_task():
    assert task_metrics(UNSOLVED) == {
        "plan/solved": 0.0,
        "plan/solvable": 0.0,
        "plan/planning_time_s": 10.0,
        "plan/roadmap_vertices": 120,
    }
    assert task_curves(UNSOLVED) == []


def test_a_task_run_starts_its_wall_time_before_it_is_logged():
    assert task_started_ms(UNSOLVED, now_s=1000.0) == 1000 * (1000 - 10)
    long = {**UNSOLVED, "planning": {**UNSOLVED["planning"], "solvability_time_s": 60.0}}
    assert task_started_ms(long, now_s=1000.0) == 1000 * (1000 - 70)
    assert task_started_ms({**UNSOLVED, "wall_s": 12.5}, now_s=1000.0) == 987_500


def test_metrics_of_a_solved_task():
    m = task_metrics(SOLVED)
    assert m["plan/solved"] == 1.0 and m["plan/solvable"] == 1.0 and m["plan/n_waypoints"] == 4
    assert m["plan/point_bound_ms_per_config"] == 2.5
    names = ("initial", "bo", "random", "exhaustive")
    assert [m[f"plan/point_bound/{t}"] for t in names] == [0.4, 0.1, 0.3, 0.2]
    assert [m[f"plan/p_robot/{t}"] for t in names] == [0.4, 0.05, 0.2, 0.1]
    assert m["plan/point_bound_sum/bo"] == pytest.approx(0.11)
    assert m["plan/optimization_time_s/bo"] == 1.5 and m["plan/n_evaluations/random"] == 2
    # No importance-sampled waypoint: no importance p-value
    assert "plan/monte_carlo/initial/importance_p_value" not in m
    assert m["plan/monte_carlo/initial/binomial_p_value"] < 1e-6  # 30 hits where 10 allowed
    assert m["plan/monte_carlo/bo/importance_p_value"] < 1e-6  # 1e-3 +- 1e-4 against 2e-4
    assert m["plan/monte_carlo/initial/waypoint_violations"] == 1
    assert m["plan/monte_carlo/bo/importance_violations"] == 1
    assert m["plan/monte_carlo/initial/trajectory_estimate"] == pytest.approx(0.03)
    assert m["plan/simulated/bo"] == 0.25 and m["plan/simulated/initial"] == 0.5
    assert m["plan/unconverged/initial"] == 1
    assert all(key.startswith("plan/") for key in m)
    assert len(m) == 4 + 2 + 4 * 3 + 3 * 2 + (4 + 5) + 2 * 2
    assert not any("collision_bound" in key or "collision_rate" in key for key in m)


def test_params_and_curves_of_a_task():
    params = task_params(SOLVED)
    assert params == {
        "task": "task000",
        "start": [0.0, 0.123456789, 0.0],
        "goal": [0.01, 0.02, 0.03],
        "planning_status": "Exact solution",
    }
    curves = task_curves(SOLVED)
    assert [c for c in curves if c[0] == "plan/objective_history/bo"] == [
        ("plan/objective_history/bo", 0.4, 0),
        ("plan/objective_history/bo", 0.2, 1),
        ("plan/objective_history/bo", 0.1, 2),
    ]
    assert len(curves) == 9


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


def test_summary_counts_solved_of_solvable_and_tables_every_seed():
    undecided = {**UNSOLVED, "planning": {**UNSOLVED["planning"], "solvable": None}}
    solvable_unsolved = {**UNSOLVED, "planning": {**UNSOLVED["planning"], "solvable": True}}
    s = summarize([SOLVED, UNSOLVED, undecided, solvable_unsolved])
    assert (s["n_tasks"], s["tasks_solved"], s["tasks_solvable"], s["tasks_undecided"]) == (
        4,
        1,
        2,
        1,
    )
    assert s["success_rate"] == 0.5 and s["objective"] == "p_robot"
    table = s["table"]
    assert list(table) == ["initial", "bo", "random", "exhaustive"]
    assert (
        table["bo"]["p_robot"]["mean"] == pytest.approx(0.05) and table["bo"]["p_robot"]["n"] == 3
    )
    assert table["initial"]["p_robot"]["n"] == 1
    assert table["random"]["point_bound"]["mean"] == pytest.approx(0.3)
    pooled = table["bo"]["simulated"]
    assert pooled["pooled"]["p"] == 0.25 and pooled["n_rollouts"] == 4
    assert pooled["n_unconverged"] == 1 and table["random"]["simulated"] is None
    # Least clearance minus spread at the endpoints over every task: 0.004 - 0.0045
    assert s["endpoints"]["least_margin"] == pytest.approx(-0.0005)
    assert s["endpoints"]["spread"]["n"] == 8


def test_comparisons_pair_every_seed_and_agree_with_scipy():
    second = {
        **SOLVED,
        "seeds": {
            "bo": _seeds(_BO, [3, 2]),
            "random": _seeds(_RANDOM, [8, 2]),
            "exhaustive": _seeds(_EXHAUSTIVE, [1, 9]),
        },
    }
    out = comparisons([SOLVED, second, UNSOLVED], "p_robot")
    bo = [0.05, 0.04, 0.06, 0.05, 0.03, 0.02]
    random = [0.20, 0.15, 0.06, 0.20, 0.08, 0.02]
    test = out["bo_vs_random"]
    assert (test["n_pairs"], test["a_lower"], test["b_lower"], test["ties"]) == (6, 4, 0, 2)
    untied = [(a, b) for a, b in zip(bo, random, strict=True) if a != b]
    reference = wilcoxon([a for a, _ in untied], [b for _, b in untied])
    assert test["p_value"] == pytest.approx(reference.pvalue)
    assert test["rank_biserial"] == 1.0
    assert test["evaluations"]["bo"]["mean"] == 2 and test["evaluations"]["random"]["mean"] == 2
    exhaustive = out["bo_vs_exhaustive"]
    assert exhaustive["a_lower"] + exhaustive["b_lower"] + exhaustive["ties"] == 6
    # On the point bound every seed of a task has the seed-0 value here: all pairs differ
    by_bound = comparisons([SOLVED], "point_bound")["bo_vs_random"]
    assert by_bound["a_lower"] == 3 and by_bound["median_difference"] == pytest.approx(-0.2)


def test_summary_refuses_records_of_different_objectives():
    other = {**SOLVED, "objective": "point_bound"}
    with pytest.raises(ValueError, match="different objectives"):
        summarize([SOLVED, other])


def test_plan_summary_adds_what_the_plan_ran_on():
    summary = plan_summary([SOLVED, UNSOLVED], _Env(), _Network(), "m.pt", 1, "abc", 12.0)
    assert summary["n_tasks"] == 2 and summary["tasks_solved"] == 1
    assert summary["success_rate"] == 1.0
    assert summary["table"]["bo"]["point_bound_sum"]["mean"] == pytest.approx(0.11)
    assert summary["comparisons"]["bo_vs_random"]["a_lower"] == 2
    assert {k: summary[k] for k in ("env", "env_triangles", "model_uri", "n_components")} == {
        "env": "cavity",
        "env_triangles": 6000,
        "model_uri": "m.pt",
        "n_components": 3,
    }
    assert (summary["skipped_finished"], summary["plan_key"], summary["wall_s"]) == (1, "abc", 12.0)
    assert set(summary) - {"env", "env_triangles", "model_uri", "n_components"} - {
        "skipped_finished",
        "planning_timeouts",
        "plan_key",
        "wall_s",
    } == set(summarize([SOLVED]))
    assert summary["planning_timeouts"] == 1  # the time limit, not the roadmap size, ended it
    full = {**UNSOLVED, "planning": {**UNSOLVED["planning"], "status": "No solution"}}
    later = plan_summary([SOLVED, full], _Env(), _Network(), "m.pt", 0, "abc", 1.0)
    assert later["planning_timeouts"] == 0
