"""The whole pipeline on the six-tendon, two-segment robot (conf/robot/rao_2seg.yaml), nano data.

Every stage's own ``run(cfg)``, composed as its command line would be with ``robot=rao_2seg
paths=rao_2seg``: simulate (the robot's own camera rig and tendon friction from
conf/lab/rao_2seg.yaml), a K = 1, 2 sweep, the evaluation with both physics baselines, the
risk model, a plan in the cavity built around the 0.4 m robot, and the Cosserat benchmark.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from tdcr_mdn.cli import bench, evaluate, plan, simulate, train, train_risk
from tdcr_mdn.data import load_split
from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.planning import RiskModel
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.training.sweep import start_parent, summarize
from tests.helpers.configs import TINY_TRAINING, compose_config
from tests.helpers.nano_project import EVAL_FAST, tracking_env
from tests.helpers.risk import save_gaussian_risk

ROBOT = ["robot=rao_2seg", "paths=rao_2seg"]
PLAN_FAST = [
    "tasks.n_tasks=1",
    "planner.prm.time_limit=10.0",
    "planner.prm.n_waypoints=6",
    "planner.optimizer.n_iterations=2",
    "planner.optimizer.n_candidates=16",
    "planner.optimizer.refit_every=2",
    "planner.search.methods=[bo,random]",
    "validation.mc_samples=500",
    "validation.importance_samples=0",
    "validation.n_rollouts=2",
    "validation.risk_samples=64",
    "validation.rollout_trajectories=[initial]",
    "planner.search.risk_samples=32",
    "planner.search.max_evaluations.p_robot=2",
    "planner.search.solvability_time_limit=5.0",
    "figures.enabled=false",
    "+env.sections=32",
    "+env.arc_points=16",
    "+env.obstacle_subdivisions=1",
]


def _compose(name: str, root: Path, uri: str, *overrides: str):
    """``conf/<name>.yaml`` for rao_2seg (tdcr-train has no robot: its data set names it)."""
    robot = ROBOT[1:] if name == "train" else ROBOT
    return compose_config(name, *robot, f"paths.root_dir={root}", f"tracking.uri={uri}", *overrides)


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """Simulated nano data of rao_2seg and a K = 1, 2 sweep on it."""
    root = tmp_path_factory.mktemp("rao")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    with tracking_env(uri):
        summary = simulate.run(_compose("simulate", root, uri, "data=nano", "progress=false"))
        overrides = [*TINY_TRAINING, "trainer.max_epochs=2", "sweep=n_components",
                     "sweep_name=n_components", "registry.name=tdcr-mdn-rao-nano"]  # fmt: skip
        cfg = _compose("train", root, uri, *overrides)
        parent = start_parent(cfg, overrides, {"model.n_components": "1,2"})
        for k in (1, 2):
            train.run(_compose("train", root, uri, *overrides, f"model.n_components={k}"), parent)
        sweep = summarize(cfg, parent)
    return root, uri, summary, sweep


def test_simulate_writes_six_tendon_data_under_the_robots_own_folders(project):
    root, _, summary, _ = project
    split = load_split(root / "data" / "rao_2seg" / "nano" / "train")
    assert split.configs.shape[1] == 6 and summary["counts"]["train_configs"] == 6
    assert split.meta["robot"]["name"] == "rao_2seg"
    # the robot's own rig (0.8 m away) and friction (tip tendons 2x), not the reference's
    assert [c["position"][0] for c in split.meta["sensor"]["cameras"]] == [0.8, -0.8]
    assert split.meta["uncertainty"]["tendon_scale"] == [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    # 3 points per tendon: 3 ** 6 = 729 candidates (within data.max_grid_size)
    assert summary["counts"]["grid_points"] == 729
    lo, hi = np.array([-0.016] * 6), np.array([0.016] * 6)
    assert np.all(split.configs >= lo - 1e-6) and np.all(split.configs <= hi + 1e-6)
    # the whole body is in the clouds: points up to the tip's height (0.4 m when straight)
    assert split.points[:, 2].max() > 0.3
    assert not (root / "data" / "nano").exists()  # the reference robot's folder untouched


def test_the_sweep_trains_six_input_networks_and_selects_one(project):
    root, _, _, sweep = project
    assert sweep["selection"]["job"] in ("k01", "k02")
    job = sweep["jobs"][sweep["selection"]["job"]]
    assert Path(job["model_dir"]).is_relative_to(root / "models" / "rao_2seg")
    net = MixtureDensityNetwork.load(Path(job["model_dir"]) / "mdn.pt")
    assert net.n_tendons == 6 and net.robot_config["name"] == "rao_2seg"


def test_evaluate_scores_the_six_tendon_model_and_refuses_another_robot(project):
    root, uri, _, _ = project
    with tracking_env(uri):
        record = evaluate.run(_compose("evaluate", root, uri, *EVAL_FAST))
        assert set(record["baselines"]) >= {"cosserat", "constant_curvature"}
        assert all(np.isfinite(b["nll"]) for b in record["baselines"].values())
        assert np.isfinite(record["nll"]) and not record["skipped"].get(
            "baseline/constant_curvature"
        )
        assert (root / "reports" / "rao_2seg" / "eval.json").is_file()
        reference = compose_config(
            "evaluate", "paths=rao_2seg", f"paths.root_dir={root}", f"tracking.uri={uri}",
            *EVAL_FAST,
        )  # fmt: skip
        with pytest.raises(ValueError, match="another robot"):
            evaluate.run(reference)


def test_risk_model_plan_and_bench_run_with_six_tendons(project):
    root, uri, _, _ = project
    with tracking_env(uri):
        record = train_risk.run(
            _compose("train_risk", root, uri, "data=nano", "registry.enabled=false")
        )
        risk = RiskModel.load(root / "models" / "rao_2seg" / "risk" / "actuation.pt")
        assert risk.robot.n_tendons == 6 and record["fit"]["captures"] == 24
        # plan with a risk model whose support covers the box (nano's six configurations
        # leave no valid start and goal pair in the cavity)
        cfg = _compose("plan", root, uri, *PLAN_FAST)
        robot_cfg = OmegaConf.to_container(cfg.robot, resolve=True)
        lo, hi = (t.numpy() for t in TendonRobot.from_config(robot_cfg).displacement_limits)
        axes = [np.linspace(a, b, 5) for a, b in zip(lo, hi, strict=True)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 6)
        file = save_gaussian_risk(root / "gauss.pt", robot_cfg, grid)
        report = plan.run(_compose("plan", root, uri, *PLAN_FAST, f"risk_model={file}"))
        assert report["n_tasks"] == 1 and report["tasks_solved"] == 1
        written = json.loads((root / "reports" / "rao_2seg" / "plan.json").read_text())
        waypoints = next(iter(
            json.loads(p.read_text())["trajectories"]["bo"]["waypoints"]
            for p in (root / "reports" / "rao_2seg" / "plan" / "tasks").glob("*.json")
        ))  # fmt: skip
        assert written["tasks_solved"] == 1 and np.asarray(waypoints).shape[1] == 6
        # the environment is built around the 0.4 m robot: twice the reference chamber
        assert report["env"] == "cavity"

        cfg = compose_config(
            "bench", "bench=robot", "robot=rao_2seg", f"paths.root_dir={root}",
            "tracking.enabled=false", "bench.run.batch_sizes=[1,8]", "bench.run.repeats=1",
            "gemm_size=0",
        )  # fmt: skip
        bench.run(cfg)
        records = json.loads((root / "reports" / "bench" / "robot.json").read_text())["records"]
        assert {r["case"] for r in records} == {"tension_noload", "tension_gravity",
                                                "displacement_gravity"}  # fmt: skip
        assert all(r["configs_per_s"] > 0 and r["n_nodes"] == 21 for r in records)


def test_a_data_set_of_another_robot_is_never_replaced(project):
    """The reference robot's nano preset aimed at rao_2seg's folder: refused, nothing written."""
    root, uri, _, _ = project
    folder = root / "data" / "rao_2seg" / "nano"
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}
    cfg = compose_config(
        "simulate", "data=nano", f"paths.root_dir={root}", f"paths.data_dir={folder.parent}",
        f"tracking.uri={uri}", "tracking.enabled=false", "progress=false",
    )  # fmt: skip
    with pytest.raises(
        ValueError, match=r"holds a data set of robot 'rao_2seg'.*robot 'tdcr_4tendon'"
    ):
        simulate.run(cfg)
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()} == before
