"""tdcr-plan end to end: a tiny MDN fitted to the robot, a small cavity, two tasks, MLflow."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import mlflow
import pytest
from hydra import compose, initialize_config_dir
from mlflow.tracking import MlflowClient

from tdcr_mdn.cli.plan import run
from tdcr_mdn.tracking.artifacts import SweepJob, SweepSummary, resolve_model
from tdcr_mdn.tracking.runs import Tracker
from tests.helpers.headline import check_headline
from tests.helpers.paths import CONF_DIR

SMALL = [
    "tasks.n_tasks=2",
    "planner.prm.time_limit=10.0",
    "planner.prm.n_waypoints=6",
    "planner.optimizer.n_iterations=3",
    "planner.optimizer.n_candidates=32",
    "planner.optimizer.refit_every=2",
    "validation.mc_samples=2000",
    "validation.importance_samples=2000",
    "validation.importance_below=1.0",  # every waypoint: the tiny model's bounds are large
    "validation.n_rollouts=3",
    "validation.risk_samples=200",
    "planner.search.risk_samples=64",
    "planner.search.max_evaluations.p_robot=3",
    "planner.search.solvability_time_limit=5.0",
    "+env.sections=32",
    "+env.arc_points=16",
    "+env.obstacle_subdivisions=1",
]


def _compose(root: Path, overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(
            config_name="plan",
            overrides=[
                f"paths.root_dir={root}",
                f"tracking.uri=sqlite:///{root}/mlflow.db",
                f"tracking.artifact_location={root}/mlartifacts",
                *overrides,
            ],
        )


def test_plan_end_to_end_writes_reports_and_mlflow_runs_and_resumes(
    tiny_model, tiny_risk, tmp_path, monkeypatch
):
    # setup_mlflow exports the store's URI; monkeypatch takes it back after the test
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/mlflow.db")
    cfg = _compose(tmp_path, [f"checkpoint.uri={tiny_model}", f"risk_model={tiny_risk}", *SMALL])
    summary = run(cfg)
    report = json.loads((tmp_path / "reports" / "plan.json").read_text())
    solved = report["tasks_solved"]
    numbers = check_headline(tmp_path / "reports" / "plan.json", at_least=10)
    assert numbers["tasks"] == 2 and numbers["tasks_solved"] == solved
    assert numbers["planning_timeouts"] == report["planning_timeouts"] == 0  # the lazy PRM
    assert numbers["bo_p_robot"] == report["table"]["bo"]["p_robot"]["mean"]
    assert report["n_tasks"] == 2 and solved >= 1 and report["objective"] == "p_robot"
    assert report["tasks_solvable"] + report["tasks_undecided"] <= 2
    assert report["success_rate"] == solved / report["tasks_solvable"]
    table = report["table"]
    assert set(table) == {"initial", "bo", "random", "exhaustive"}
    for row in table.values():
        assert row["point_bound_sum"]["mean"] >= row["point_bound"]["mean"] - 1e-15
        assert 0.0 <= row["p_robot"]["mean"] <= 1.0
    assert table["bo"]["simulated"]["n_rollouts"] + table["bo"]["simulated"]["n_unconverged"] == (
        3 * solved
    )
    assert table["random"]["simulated"] is None  # rolled out: initial and bo
    for other in ("random", "exhaustive"):
        test = report["comparisons"][f"bo_vs_{other}"]
        assert test["n_pairs"] == solved
        assert test["a_lower"] + test["b_lower"] + test["ties"] == solved
    assert report["endpoints"]["spread"]["n"] == 4 and report["endpoints"]["least_margin"] > 0
    mc = report["monte_carlo"]["all"]
    assert mc["trajectories"] == 4 * solved and mc["alpha"] == 0.05
    assert 0.0 <= mc["binomial"]["p_value"] <= 1.0 and mc["binomial"]["method"] == "exact binomial"
    assert report["timing"]["point_bound_ms_per_config"]["mean"] > 0
    text = json.dumps(report)
    assert "collision_bound" not in text and "collision_rate" not in text
    out = tmp_path / "reports" / "plan"
    tasks = json.loads((out / "tasks.json").read_text())["tasks"]
    assert len(tasks) == 2
    records = [json.loads((out / "tasks" / f"{t['name']}.json").read_text()) for t in tasks]
    for record in records:
        if not record["solved"]:
            continue
        name = record["task"]["name"]
        for suffix in ("objective.png", "scene.png", "scene.html"):
            assert (out / f"{name}_{suffix}").stat().st_size > 1000
        html = (out / f"{name}_scene.html").read_text(encoding="utf-8")
        assert '<script charset="utf-8" src="plotly.min.js"' in html and "cdn.plot.ly" not in html
        assert (out / "plotly.min.js").stat().st_size > 1_000_000  # offline: plotly.js beside
        for method in ("bo", "random", "exhaustive"):
            traj = record["trajectories"][method]
            history = traj["objective_history"]
            assert all(b <= a for a, b in itertools.pairwise(history))
            assert traj["waypoints"][0] == record["trajectories"]["initial"]["waypoints"][0]
        rollout = record["rollouts"]["initial"]
        assert rollout["n"] + rollout["n_unconverged"] == 3 and 0 <= rollout["k"] <= rollout["n"]
    solved_record = next(r for r in records if r["solved"])

    mlflow.set_tracking_uri(f"sqlite:///{tmp_path}/mlflow.db")
    client = MlflowClient()
    exp = client.get_experiment_by_name(cfg.tracking.experiment)
    runs = client.search_runs([exp.experiment_id])
    parents = [r for r in runs if r.data.tags.get("tdcr.stage") == "plan"]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents[0].info.run_id]
    assert len(parents) == 1 and len(children) == 2
    assert parents[0].data.metrics["plan/tasks_solved"] == solved
    assert parents[0].data.params["risk_model"] == str(tiny_risk)
    name = solved_record["task"]["name"]
    child = next(c for c in children if c.data.params["task"] == name)
    for key in ("plan/point_bound/initial", "plan/point_bound/bo", "plan/p_robot/exhaustive",
                "plan/p_robot/bo", "plan/point_bound_sum/bo", "plan/simulated/bo",
                "plan/monte_carlo/bo/binomial_p_value", "plan/solvable",
                "plan/planning_time_s", "plan/optimization_time_s/bo"):  # fmt: skip
        assert key in child.data.metrics
    assert (
        child.data.metrics["plan/p_robot/bo"] == solved_record["trajectories"]["bo"]["p_robot"]["p"]
    )
    # the task's run lasts as long as the task did (it is logged when the task is done)
    duration_s = (child.info.end_time - child.info.start_time) / 1000
    assert solved_record["wall_s"] - 0.01 <= duration_s <= solved_record["wall_s"] + 30
    assert "plan/monte_carlo/all/binomial/p_value" in parents[0].data.metrics
    history = client.get_metric_history(child.info.run_id, "plan/objective_history/bo")
    assert [h.value for h in sorted(history, key=lambda h: h.step)] == pytest.approx(
        solved_record["trajectories"]["bo"]["objective_history"]
    )
    artifacts = {a.path for a in client.list_artifacts(child.info.run_id, "figures")}
    assert any(p.endswith("_scene.html") for p in artifacts)

    again = run(cfg)  # every task is finished: skipped, same numbers, no new runs
    assert again["skipped_finished"] == 2
    assert again["table"] == summary["table"]
    runs = client.search_runs([exp.experiment_id])
    assert len(runs) == 3


def test_model_for_another_robot_is_refused(tiny_model, tmp_path):
    cfg = _compose(tmp_path, [f"checkpoint.uri={tiny_model}", "tracking.enabled=false",
                              "robot.length=0.25"])  # fmt: skip
    with pytest.raises(ValueError, match=r"trained for another robot .*length"):
        run(cfg)
    three = _compose(
        tmp_path,
        [f"checkpoint.uri={tiny_model}", "tracking.enabled=false",
         "robot.tendons=[{offset: 0.008, angle_deg: 0.0}, {offset: 0.008, angle_deg: 120.0}, "
         "{offset: 0.008, angle_deg: 240.0}]"],
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"n_tendons=4 but robot .* has 3 tendons"):
        run(three)


def test_task_file_with_an_invalid_goal_is_refused(tiny_model, tiny_risk, tmp_path):
    file = tmp_path / "tasks.json"
    outside = [0.0, 0.0, 0.0, 0.0]
    file.write_text(
        json.dumps([{"name": "home", "start": outside, "goal": [0.04, -0.01, -0.01, 0.04]}])
    )
    cfg = _compose(tmp_path, [f"checkpoint.uri={tiny_model}", "tracking.enabled=false",
                              f"risk_model={tiny_risk}", f"tasks.file={file}"])  # fmt: skip
    with pytest.raises(ValueError, match=r"task 'home'"):
        run(cfg)


def test_missing_model_is_a_clear_error(tmp_path):
    cfg = _compose(tmp_path, ["tracking.enabled=false"])
    with pytest.raises(FileNotFoundError, match=r"checkpoint\.sweep='n_components': there is no"):
        run(cfg)


def _sweep_summary(file: Path, model_dir: Path) -> None:
    """A sweep summary whose selected job k03 is ``model_dir``."""
    job = SweepJob(
        n_components=3, val_nll=0.0, test_nll=0.0, collapsed=False, epochs=1, best_epoch=0,
        mode={}, val_mode={}, mean_weights=[1 / 3] * 3, model_dir=str(model_dir), run_id=None,
        selected=True,
    )  # fmt: skip
    selection = {"job": "k03", "n_components": 3, "dead_weight": 0.01}
    SweepSummary("n_components", "key", None, selection, {"k03": job}).write(file)


def test_model_source_sweep_summary_then_registry(tiny_model, tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/mlflow.db")

    def resolve_model_uri(cfg, tracking: bool = False) -> str:
        tracker = Tracker.from_config(cfg.tracking) if tracking else None
        client = tracker.client if tracker is not None else None
        return resolve_model(cfg.checkpoint, cfg.paths.sweeps_dir, client=client).uri

    summary = tmp_path / "reports" / "sweeps" / "n_components.json"
    _sweep_summary(summary, tiny_model.parent)
    assert resolve_model_uri(_compose(tmp_path, [])) == str(tiny_model)
    explicit = _compose(tmp_path, ["checkpoint.uri=models:/other/2"])
    assert resolve_model_uri(explicit) == "models:/other/2"
    summary.unlink()
    assert resolve_model_uri(_compose(tmp_path, []), tracking=True) == "models:/tdcr-mdn/latest"
