"""Task sets: generated tasks have real work; task files are read and checked, errors named."""

import json

import numpy as np
import pytest
import trimesh

from tdcr_mdn.planning import Environment, MixtureValidity, StateValidity
from tdcr_mdn.planning.tasks import Task, check_tasks, generate_tasks, load_tasks

LOWER, UPPER = np.zeros(2), np.ones(2)


def _wall(d):
    """Invalid inside the wall 0.45 < x < 0.55 below y = 0.85 (a gap above it)."""
    return ~((d[:, 0] > 0.45) & (d[:, 0] < 0.55) & (d[:, 1] < 0.85))


WALL = StateValidity(_wall, resolution=0.005)


def test_generated_tasks_are_valid_with_colliding_straight_lines_and_seeded():
    tasks = generate_tasks(WALL, LOWER, UPPER, n_tasks=20, seed=3, min_separation=0.1)
    assert len(tasks) == 20 and len({t.name for t in tasks}) == 20
    for t in tasks:
        assert WALL.states_valid(np.stack([t.start, t.goal])).all()
        assert not WALL.motion_valid(t.start, t.goal)
        assert np.linalg.norm(t.goal - t.start) >= 0.1
        assert ((t.start >= LOWER) & (t.start <= UPPER)).all()
    again = generate_tasks(WALL, LOWER, UPPER, n_tasks=20, seed=3, min_separation=0.1)
    assert all(np.array_equal(a.start, b.start) for a, b in zip(tasks, again, strict=True))
    other = generate_tasks(WALL, LOWER, UPPER, n_tasks=20, seed=4, min_separation=0.1)
    assert not all(np.array_equal(a.start, b.start) for a, b in zip(tasks, other, strict=True))


def test_feasibility_filter_applies_to_start_and_goal():
    tasks = generate_tasks(WALL, LOWER, UPPER, n_tasks=5, seed=0, feasible=lambda d: d[:, 1] < 0.5)
    assert all(t.start[1] < 0.5 and t.goal[1] < 0.5 for t in tasks)


def test_generated_tasks_under_the_mixture_rule(point_predictor):
    # A closed box with a sphere obstacle in the middle of the means' plane.
    box = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
    box.apply_translation([0.0, 0.0, 0.05])
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    ball.apply_translation([0.0, 0.0, 0.05])
    env = Environment(trimesh.util.concatenate([box, ball]), free_space="cavity")
    validity = MixtureValidity(point_predictor, env, clearance=0.005, resolution=0.01)
    tasks = generate_tasks(validity, LOWER, UPPER, n_tasks=4, seed=1)
    for t in tasks:
        assert validity.states_valid(np.stack([t.start, t.goal])).all()
        assert not validity.motion_valid(t.start, t.goal)
    check_tasks(tasks, validity, LOWER, UPPER)  # generated tasks pass the file check


def test_generation_says_why_it_cannot_find_tasks():
    free = StateValidity(lambda d: np.ones(len(d), bool), resolution=0.01)
    with pytest.raises(ValueError, match="free straight line"):
        generate_tasks(free, LOWER, UPPER, n_tasks=3, max_pairs=50)
    nothing = StateValidity(lambda d: np.zeros(len(d), bool), resolution=0.01)
    with pytest.raises(ValueError, match="usable configurations"):
        generate_tasks(nothing, LOWER, UPPER, n_tasks=3, max_samples=512)
    with pytest.raises(ValueError, match="n_tasks"):
        generate_tasks(WALL, LOWER, UPPER, n_tasks=0)


def test_task_files_round_trip_in_json_and_csv(tmp_path):
    tasks = [
        Task("a", np.array([0.1, 0.2]), np.array([0.9, 0.3])),
        Task("b", np.zeros(2), np.ones(2)),
    ]
    (tmp_path / "t.json").write_text(json.dumps({"tasks": [t.to_dict() for t in tasks]}))
    (tmp_path / "t.csv").write_text(
        "name,start_0,start_1,goal_0,goal_1\na,0.1,0.2,0.9,0.3\nb,0,0,1,1\n"
    )
    for file in ("t.json", "t.csv"):
        loaded = load_tasks(tmp_path / file, n_tendons=2)
        assert [t.name for t in loaded] == ["a", "b"]
        for x, y in zip(loaded, tasks, strict=True):
            np.testing.assert_array_equal(x.start, y.start)
            np.testing.assert_array_equal(x.goal, y.goal)
    (tmp_path / "list.json").write_text(json.dumps([{"start": [0.1, 0.2], "goal": [0.9, 0.3]}]))
    assert load_tasks(tmp_path / "list.json", 2)[0].name == "task000"


CSV_HEADER = "name,start_0,start_1,goal_0,goal_1\n"
BAD_FILES = {
    "count.json": (
        '[{"name": "t1", "start": [0.1], "goal": [0.2, 0.3]}]',
        r"'t1'.*start has 1 values",
    ),
    "nan.json": ('[{"name": "t2", "start": [0.1, "x"], "goal": [0, 0]}]', r"'t2'.*start\[1\]='x'"),
    "missing.json": ('[{"name": "t3", "start": [0.1, 0.2]}]', r"'t3'.*missing 'goal'"),
    "keys.json": ('[{"name": "t4", "start": [0, 0], "goal": [1, 1], "via": 1}]', "unknown keys"),
    "broken.json": ("[{", "not valid JSON"),
    "empty.json": ("[]", "no tasks"),
    "row.csv": (CSV_HEADER + "ok,0,0,1,1\nbad,0,zz,1,1\n", r"row 3 \('bad'\).*start\[1\]='zz'"),
    "header.csv": ("name,start_0,goal_0\nx,0,1\n", r"lacks columns \['start_1', 'goal_1'\]"),
    "tasks.txt": ("", "unknown format"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_task_files_name_the_problem(tmp_path, name):
    text, message = BAD_FILES[name]
    (tmp_path / name).write_text(text)
    with pytest.raises(ValueError, match=message):
        load_tasks(tmp_path / name, n_tendons=2)


def test_missing_task_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"tasks\.file"):
        load_tasks(tmp_path / "absent.json", 2)


def test_tasks_with_an_invalid_start_or_goal_are_named():
    good = Task("fine", np.array([0.1, 0.5]), np.array([0.9, 0.5]))
    check_tasks([good], WALL, LOWER, UPPER)
    in_wall = Task("blocked", np.array([0.5, 0.5]), np.array([0.9, 0.5]))
    with pytest.raises(ValueError, match=r"task 'blocked': the start configuration .* not valid"):
        check_tasks([good, in_wall], WALL, LOWER, UPPER)
    goal_in_wall = Task("late", np.array([0.1, 0.5]), np.array([0.5, 0.2]))
    with pytest.raises(ValueError, match=r"task 'late': the goal configuration"):
        check_tasks([goal_in_wall], WALL, LOWER, UPPER)
    outside = Task("far", np.array([0.1, 1.5]), np.array([0.9, 0.5]))
    with pytest.raises(ValueError, match=r"task 'far': start\[1\]=1.5 m is outside"):
        check_tasks([outside], WALL, LOWER, UPPER)
    with pytest.raises(ValueError, match="unique"):
        check_tasks([good, good], WALL, LOWER, UPPER)
