"""The task cache: keys follow every input of a task's result, records round-trip."""

import json

import numpy as np
import pytest
import torch
import trimesh

from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.planning import Environment, RiskModel
from tdcr_mdn.planning.cache import (
    environment_sha256,
    network_sha256,
    plan_keys,
    read_task_record,
    risk_model_sha256,
    task_record_file,
    write_task_record,
)
from tdcr_mdn.planning.pipeline import PlanContext, cached_task
from tdcr_mdn.planning.prm import PlannedPath
from tdcr_mdn.planning.tasks import Task
from tdcr_mdn.robot import TendonRobot
from tests.helpers.risk import gaussian_risk
from tests.helpers.robot_configs import robot_cfg

BLOCKS = {
    "robot": {"name": "tdcr_4tendon", "length": 0.2},
    "uncertainty": {"name": "hysteresis", "play_weights": [0.25, 0.25]},
    "planner": {"optimizer": {"n_iterations": 50}},
    "validation": {"mc_samples": 10000, "rollout_trajectories": ["initial", "bo"]},
}


def _network(seed: int = 0) -> MixtureDensityNetwork:
    torch.manual_seed(seed)
    return MixtureDensityNetwork(4, 2, width=8, depth=1)


def _env(size: float = 0.6) -> Environment:
    return Environment(trimesh.creation.box(extents=[size] * 3), free_space="cavity")


def _tasks() -> list[Task]:
    return [
        Task("task000", np.zeros(4), np.full(4, 0.01)),
        Task("task001", np.full(4, 0.02), np.array([0.0, 0.01, 0.02, 0.03])),
    ]


def _keys(network=None, env=None, tasks=None, **blocks):
    return plan_keys(
        _tasks() if tasks is None else tasks,
        network=_network() if network is None else network,
        env=_env() if env is None else env,
        **{**BLOCKS, **blocks},
    )


def test_keys_are_stable_for_the_same_inputs(tmp_path):
    keys = _keys()
    assert keys == _keys()
    assert len(keys.tasks) == 2 and len(set(keys.tasks)) == 2
    assert all(len(k) == 16 for k in (*keys.tasks, keys.plan, keys.common))
    # the same weights from a file hash the same: the key names the model, not its source
    loaded = MixtureDensityNetwork.load(_network().save(tmp_path / "mdn.pt"))
    assert network_sha256(loaded) == network_sha256(_network()) == keys.model_sha256
    assert _keys(network=loaded) == keys
    # a plain-JSON round trip of the config blocks (e.g. read back from a file) is the same
    assert _keys(**json.loads(json.dumps(BLOCKS))) == keys


def _other_weights() -> MixtureDensityNetwork:
    network = _network()
    with torch.no_grad():
        next(iter(network.parameters())).view(-1)[0] += 1e-3
    return network


@pytest.mark.parametrize(
    "change",
    [
        {"network": _other_weights()},
        {"env": _env(size=0.61)},
        {"robot": {**BLOCKS["robot"], "length": 0.25}},
        {"uncertainty": {**BLOCKS["uncertainty"], "name": "none"}},
        {"planner": {"optimizer": {"n_iterations": 51}}},
        {"validation": {**BLOCKS["validation"], "mc_samples": 2000}},
    ],
    ids=["weights", "environment", "robot", "uncertainty", "planner", "validation"],
)
def test_every_shared_input_changes_every_key(change):
    keys, changed = _keys(), _keys(**change)
    assert changed.common != keys.common and changed.plan != keys.plan
    assert not set(changed.tasks) & set(keys.tasks)


def test_a_changed_task_changes_its_key_and_the_plan_key_only():
    tasks = _tasks()
    moved = [tasks[0], Task("task001", tasks[1].start, tasks[1].goal + 1e-6)]
    keys, changed = _keys(), _keys(tasks=moved)
    assert changed.common == keys.common
    assert changed.tasks[0] == keys.tasks[0] and changed.tasks[1] != keys.tasks[1]
    assert changed.plan != keys.plan
    renamed = [Task("home", tasks[0].start, tasks[0].goal), tasks[1]]
    assert _keys(tasks=renamed).tasks[0] != keys.tasks[0]


def test_environment_hash_follows_triangles_and_free_space_rule():
    box = trimesh.creation.box(extents=[0.6] * 3)
    assert environment_sha256(_env()) == environment_sha256(_env())
    assert environment_sha256(Environment(box, free_space="soup")) != environment_sha256(_env())


def test_task_records_round_trip_through_the_cache(tmp_path):
    task, key = _tasks()[0], "0123456789abcdef"
    assert read_task_record(tmp_path, task, key) is None
    record = {"task": task.to_dict(), "solved": False, "key": key}
    file = write_task_record(tmp_path / "plan", task, key, record)
    assert file == task_record_file(tmp_path / "plan", task, key)
    assert file.name == f"task000-{key}.json"
    assert read_task_record(tmp_path / "plan", task, key) == record
    assert read_task_record(tmp_path / "plan", task, "fedcba9876543210") is None


def _unsolving_context(calls: list) -> PlanContext:
    def plan(start, goal, **kwargs):
        calls.append(kwargs.get("time_limit"))
        return PlannedPath(np.zeros((0, 4)), False, "Timeout", 0.5, 7, 9, False)

    class _Validity:
        def endpoint_margins(self, configurations):
            return np.full(len(configurations), 0.005), np.full(len(configurations), 0.002)

    return PlanContext(
        env=_env(),
        predict=None,
        risk=None,
        validity=_Validity(),
        lower=np.full(4, -0.01),
        upper=np.full(4, 0.04),
        plan=plan,
        optimize=None,
    )


def test_cached_task_runs_once_then_reuses_the_record(tmp_path):
    calls: list = []
    ctx, task = _unsolving_context(calls), _tasks()[0]
    record, fresh = cached_task(task, ctx, index=0, key="k1", cache_dir=tmp_path)
    # unsolved: a second, long-budget run decides solvability
    assert fresh and calls == [None, 60.0] and record["key"] == "k1" and not record["solved"]
    assert record["planning"]["solvable"] is False
    assert record["endpoints"] == {"clearance": [0.005] * 2, "spread": [0.002] * 2}
    assert read_task_record(tmp_path, task, "k1") == record
    again, fresh = cached_task(task, ctx, index=0, key="k1", cache_dir=tmp_path)
    assert not fresh and len(calls) == 2 and again == record
    _, fresh = cached_task(task, ctx, index=0, key="k1", cache_dir=tmp_path, force=True)
    assert fresh and len(calls) == 4
    _, fresh = cached_task(task, ctx, index=0, key="k2", cache_dir=tmp_path)
    assert fresh and len(calls) == 6


def test_keys_follow_the_risk_model_weights_and_support(tmp_path):
    robot = TendonRobot.from_config(robot_cfg())
    support = np.random.default_rng(0).uniform(0.0, 0.02, (30, 4))
    risk = gaussian_risk(robot, sigma=3e-4, support=support)
    keys = _keys(risk=risk)
    assert keys != _keys() and keys == _keys(risk=gaussian_risk(robot, 3e-4, support=support))
    # the same model from its file: the key names the weights, not the source
    file = risk.actuation.save(tmp_path / "actuation.pt")
    assert _keys(risk=RiskModel.load(file, robot=robot)) == keys
    assert risk_model_sha256(risk) == risk_model_sha256(RiskModel.load(file, robot=robot))
    assert _keys(risk=gaussian_risk(robot, 4e-4, support=support)) != keys
    assert _keys(risk=gaussian_risk(robot, 3e-4, support=support[1:])) != keys
    assert _keys(risk=gaussian_risk(robot, 3e-4)) != keys
