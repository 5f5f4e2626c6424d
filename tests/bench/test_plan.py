"""tdcr-bench plan: the bound's time per configuration on the shipped environments."""

from __future__ import annotations

import pytest
from hydra.utils import instantiate

from tests.helpers.configs import compose_config
from tests.helpers.paths import REPO_ROOT as REPO


def test_bench_plan_runs_on_a_small_problem():
    cfg = compose_config(
        "bench",
        "bench=plan",
        "bench.run.n_configs=4",
        "bench.run.n_components=[2]",
        "bench.run.repeats=1",
        "bench.run.cases=[point_bound]",
        f"paths.root_dir={REPO}",
    )
    assert cfg.bench.run._target_ == "tdcr_mdn.bench.plan.run_benchmark"
    records = instantiate(cfg.bench.run)
    cavity = [r for r in records if r["env"] == "cavity"]
    assert len(cavity) == 1 and cavity[0]["ms_per_config_cpu"] > 0
    assert {r["case"] for r in records if "skipped" not in r} == {"point_bound"}
    assert {r["env"] for r in records} == {"cavity", "collapse", "effusion"}


def test_bench_plan_reports_absent_real_meshes_as_skipped(tmp_path):
    cfg = compose_config(
        "bench",
        "bench=plan",
        "bench.run.n_configs=2",
        "bench.run.n_components=[1]",
        "bench.run.repeats=1",
        "bench.run.cases=[point_bound]",
        f"paths.root_dir={tmp_path}",  # ../shared/data is not beside it
    )
    records = {r["env"]: r for r in instantiate(cfg.bench.run)}
    assert "not found" in records["collapse"]["skipped"]
    assert "not found" in records["effusion"]["skipped"]
    assert records["cavity"]["ms_per_config_cpu"] > 0


def _tiny_tasks(tiny_model, tiny_risk) -> list[str]:
    """Overrides for the task cases: a coarse cavity, the tiny models, one task."""
    return [
        "+bench.run.envs.cavity.sections=32",
        "+bench.run.envs.cavity.arc_points=16",
        "+bench.run.envs.cavity.obstacle_subdivisions=1",
        f"bench.run.tasks.checkpoint.uri={tiny_model}",
        f"bench.run.tasks.risk_model={tiny_risk}",
        "bench.run.tasks.n_tasks=1",
    ]


def test_bench_plan_task_cases_time_the_planner_and_p_robot(tiny_model, tiny_risk, tmp_path):
    cfg = compose_config(
        "bench",
        "bench=plan",
        "bench.run.cases=[robot_risk,task]",
        *_tiny_tasks(tiny_model, tiny_risk),
        "bench.run.tasks.risk_samples=50",
        "bench.run.tasks.repeats=1",
        "bench.run.tasks.bo_iterations=2",
        "bench.run.tasks.planner.prm.n_waypoints=6",
        "bench.run.tasks.planner.optimizer.n_candidates=16",
        "bench.run.tasks.planner.search.risk_samples=16",
        f"paths.root_dir={tmp_path}",
    )
    records = instantiate(cfg.bench.run)  # the real meshes are not beside tmp_path: skipped
    assert records[0] == {"case": "models", "mdn": str(tiny_model), "risk_model": str(tiny_risk)}
    tasks = [r for r in records if r["case"] == "task" and "skipped" not in r]
    if not tasks[0]["solved"]:
        pytest.skip("the tiny model's planner found no path for the one task")
    (risk,) = [r for r in records if r["case"] == "robot_risk"]
    assert risk["ms"] > 0 and risk["samples"] == 50 and 0.0 <= risk["p_robot"] <= 1.0
    assert {r["objective"] for r in tasks} == {"p_robot", "point_bound"}
    for r in tasks:
        assert r["task_s"] == pytest.approx(r["prm_s"] + r["bo_s"])
        assert r["iterations"] <= 2 and r["end"] <= r["start"]


def test_bench_plan_task_cases_without_trained_models_say_so(tmp_path):
    cfg = compose_config(
        "bench", "bench=plan", "bench.run.cases=[task]", f"paths.root_dir={tmp_path}"
    )
    (record,) = instantiate(cfg.bench.run)
    assert record["case"] == "task" and "run make run first" in record["skipped"]


def test_bench_plan_unsolved_tasks_get_the_solvability_run(tiny_model, tiny_risk, tmp_path):
    cfg = compose_config(
        "bench",
        "bench=plan",
        "bench.run.cases=[task]",
        *_tiny_tasks(tiny_model, tiny_risk),
        "bench.run.tasks.planner.prm.n_milestones=1",  # too few to connect: unsolved
        "bench.run.tasks.planner.prm.max_milestones=1",
        "bench.run.tasks.planner.search.solvability_time_limit=2.0",
        f"paths.root_dir={tmp_path}",
    )
    records = instantiate(cfg.bench.run)
    (task,) = [r for r in records if r["case"] == "task" and "skipped" not in r]
    assert task["solved"] == 0.0 and isinstance(task["solvable"], bool)
    assert task["solvability_time_s"] > 0 and task["solvability_status"]
