"""The planning study pooled over environments from the task records on disk."""

import json

import pytest

from tdcr_mdn.cli.plan_study import run
from tdcr_mdn.io import atomic_write_json
from tdcr_mdn.planning.study import study_records, study_summary
from tests.helpers.configs import compose_config
from tests.planning.test_report import SOLVED, UNSOLVED


def _write_env(root, env, records, planned):
    folder = root / "p_robot" / env
    tasks = [
        {"name": f"task{i:03d}", "start": [0.0] * 3, "goal": [0.01] * 3} for i in range(planned)
    ]
    atomic_write_json(folder / "tasks.json", {"env": env, "tasks": tasks})
    for i, record in enumerate(records):
        named = {**record, "task": {**record["task"], "name": f"task{i:03d}"}}
        atomic_write_json(folder / "tasks" / f"task{i:03d}.json", named)


def test_the_study_pools_what_has_finished(tmp_path):
    _write_env(tmp_path, "cavity", [SOLVED, UNSOLVED], planned=2)
    _write_env(tmp_path, "effusion", [SOLVED], planned=3)  # still running: 1 of 3
    by_env = study_records(tmp_path, "p_robot", ["cavity", "effusion", "collapse"])
    assert by_env["collapse"] == {"planned": None, "records": []}  # not started
    summary = study_summary(by_env, "p_robot")
    envs = summary["environments"]
    assert (envs["cavity"]["tasks_finished"], envs["cavity"]["tasks_planned"]) == (2, 2)
    assert (envs["effusion"]["tasks_finished"], envs["effusion"]["tasks_planned"]) == (1, 3)
    assert envs["collapse"] == {"tasks_planned": None, "tasks_finished": 0}
    pooled = summary["pooled"]
    assert pooled["tasks_finished"] == 3 and pooled["tasks_solved"] == 2
    # BO against random paired over every (task, seed) of every environment: 2 tasks x 3
    test = pooled["comparisons"]["bo_vs_random"]
    assert test["n_pairs"] == 6 and envs["cavity"]["comparisons"]["bo_vs_random"]["n_pairs"] == 3
    assert pooled["table"]["bo"]["p_robot"]["n"] == 6


def test_records_of_another_objective_are_refused(tmp_path):
    _write_env(tmp_path, "cavity", [{**SOLVED, "objective": "point_bound"}], planned=1)
    with pytest.raises(ValueError, match=r"records optimise \['point_bound'\], the study is"):
        study_records(tmp_path, "p_robot", ["cavity"])


def test_the_command_writes_the_report_and_the_figure(tmp_path):
    _write_env(tmp_path / "study", "cavity", [SOLVED, UNSOLVED], planned=2)
    cfg = compose_config(
        "plan_study",
        f"paths.root_dir={tmp_path}",
        f"study_dir={tmp_path / 'study'}",
        "envs=[cavity]",
        "tracking.enabled=false",
    )
    summary = run(cfg)
    written = json.loads((tmp_path / "study" / "p_robot.json").read_text())
    assert written["pooled"]["tasks_solved"] == summary["pooled"]["tasks_solved"] == 1
    assert (tmp_path / "study" / "p_robot.png").stat().st_size > 1000
