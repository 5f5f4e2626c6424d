"""Every planning config instantiates (env/, planner/); plan.yaml's blocks follow their schemas."""

import numpy as np
import pytest
import torch
import trimesh
from hydra.errors import ConfigCompositionException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from tdcr_mdn.config import build
from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.planning import Environment, StateValidity
from tdcr_mdn.planning.figures import FigureSettings
from tdcr_mdn.planning.pipeline import build_context
from tdcr_mdn.planning.tasks import TaskSetConfig
from tdcr_mdn.planning.validation import ValidationSettings
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tests.helpers.configs import compose_config
from tests.helpers.paths import REPO_ROOT as REPO
from tests.helpers.risk import gaussian_risk


def test_planner_config_builds_partial_planner_and_optimizer():
    cfg = OmegaConf.load(REPO / "conf" / "planner" / "prm_bo.yaml")
    plan = instantiate(cfg.prm, time_limit=5.0)
    optimize = instantiate(cfg.optimizer, n_iterations=2, n_candidates=16, radius=0.05)
    validity = StateValidity(lambda d: np.abs(d[:, 0] - 0.5) > 0.1, 1e-3)
    lower, upper = np.zeros(2), np.ones(2)
    path = plan([0.1, 0.2], [0.2, 0.9], lower=lower, upper=upper, validity=validity)
    assert path.solved and len(path.waypoints) >= cfg.prm.n_waypoints
    result = optimize(
        path.waypoints,
        objective=lambda d: np.full(len(np.atleast_2d(d)), 0.01),
        validity=validity,
        lower=lower,
        upper=upper,
    )
    assert result.n_evaluations <= 2 and result.final <= result.initial


def test_plan_config_blocks_build_their_schemas():
    cfg = compose_config("plan", "checkpoint.uri=m.pt", "validation.rollout_trajectories=[bo]")
    assert (cfg.checkpoint.uri, cfg.checkpoint.k, cfg.checkpoint.registry) == (
        "m.pt",
        None,
        "tdcr-mdn",
    )
    assert cfg.paths.sweeps_dir.endswith("reports/sweeps") and cfg.fast_predictor is True
    assert cfg.checkpoint.sweep == "n_components"
    validation = build(ValidationSettings, cfg.validation, field="validation")
    assert validation.rollout_trajectories == ("bo",) and validation.mc_samples == 10_000
    assert (validation.mc_alpha, validation.importance_below) == (0.05, 1e-3)
    tasks = build(TaskSetConfig, cfg.tasks, field="tasks")
    assert tasks.file is None and tasks.n_tasks == 6
    assert build(FigureSettings, cfg.figures, field="figures").plotlyjs == "directory"


@pytest.mark.parametrize(
    "override", ["validation.mc_sample=1", "tasks.n_task=3", "figures.nstd=1", "checkpoint.url=x"]
)
def test_a_misspelt_plan_key_fails_when_hydra_composes(override):
    with pytest.raises(ConfigCompositionException, match=override.split("=")[0]):
        compose_config("plan", override)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"mc_sample": 10}, r"validation: unknown keys \['mc_sample'\]"),
        ({"mc_samples": "many"}, r"validation\.mc_samples: .*could not be converted"),
        ({"mc_samples": 0}, r"validation\.mc_samples=0: must be >= 1"),
        ({"n_rollouts": -1}, r"validation\.n_rollouts=-1: must be >= 0"),
        ({"rollout_trajectories": ["best"]}, r"unknown \['best'\]; allowed"),
        ({"path_step": 0.0}, r"validation\.path_step=0\.0: must be > 0"),
        ({"body_clearance": -1.0}, r"validation\.body_clearance=-1\.0: must be >= 0"),
        ({"mc_sigma": 3.0}, r"validation: unknown keys \['mc_sigma'\]"),
        ({"mc_alpha": 0.0}, r"validation\.mc_alpha=0\.0: must be in \(0, 0\.5\)"),
        ({"importance_samples": -1}, r"validation\.importance_samples=-1: must be >= 0"),
        ({"importance_scale": 1.0}, r"validation\.importance_scale=1\.0: must be > 1"),
        ({"importance_defensive": 0.0}, r"validation\.importance_defensive=0\.0: must be in"),
        ({"importance_below": 2.0}, r"validation\.importance_below=2\.0: must be in \[0, 1\]"),
    ],
)
def test_bad_validation_settings_name_the_field(values, message):
    with pytest.raises(ValueError, match=message):
        build(ValidationSettings, values, field="validation")


def test_bad_task_and_figure_settings_name_the_field():
    with pytest.raises(ValueError, match=r"tasks: unknown keys \['count'\]"):
        build(TaskSetConfig, {"count": 3}, field="tasks")
    with pytest.raises(ValueError, match=r"figures\.n_std=0\.0: must be > 0"):
        build(FigureSettings, {"n_std": 0.0}, field="figures")
    with pytest.raises(ValueError, match=r"figures\.plotlyjs=3: allowed directory"):
        build(FigureSettings, {"plotlyjs": 3}, field="figures")


def test_plan_context_from_the_plan_config():
    cfg = compose_config("plan", "planner.optimizer.seed=7", "validation.n_rollouts=2")
    robot = TendonRobot.from_config(cfg.robot)
    torch.manual_seed(0)
    network = MixtureDensityNetwork(robot.n_tendons, 2, width=8, depth=1)
    support = np.random.default_rng(0).uniform(0.0, 0.02, (50, robot.n_tendons))
    risk = gaussian_risk(robot, support=support)
    env = Environment(trimesh.creation.box(extents=[0.6] * 3), free_space="cavity")
    planner = instantiate(cfg.planner, _convert_="all")
    ctx = build_context(network, risk, env, robot, planner, cfg.uncertainty, cfg.validation)
    assert ctx.optimizer_seed == 7 and ctx.validation.n_rollouts == 2
    assert ctx.hysteresis == build(HysteresisConfig, cfg.uncertainty, field="uncertainty")
    assert ctx.validity.clearance == cfg.planner.validity.clearance
    assert ctx.validity.endpoint_clearance == cfg.planner.validity.endpoint_clearance
    assert ctx.validity.mixture.clearance == cfg.planner.validity.mixture_clearance
    assert ctx.validity.support.configurations.shape == support.shape and ctx.validity.risk is risk
    assert ctx.search.objective == "p_robot" and ctx.search.methods == (
        "bo",
        "random",
        "exhaustive",
    )
    assert ctx.plan.func.__name__ == "plan_prm"
    d = np.zeros((3, robot.n_tendons))
    fast, slow = ctx.predict(d), network.predict(d)
    assert torch.allclose(fast.means.double(), slow.means.double(), atol=1e-5)
    assert build_context(network, risk, env, robot, planner, None, {}).hysteresis is None
    objective = ctx.objective(0, 0)
    assert (
        objective.name == "p_robot" and len(objective.uniforms) == cfg.planner.search.risk_samples
    )
    paper = {**planner, "search": {**planner["search"], "objective": "point_bound"}}
    paper_ctx = build_context(network, risk, env, robot, paper, None, {})
    assert paper_ctx.objective(0, 0).name == "point_bound"
    off = {**planner, "validity": {**planner["validity"], "mixture_clearance": None}}
    assert build_context(network, risk, env, robot, off, None, {}).validity.mixture is None


@pytest.mark.parametrize(
    ("block", "values", "message"),
    [
        ("search", {"objective": "risk"}, r"planner\.search\.objective='risk': allowed"),
        ("search", {"methods": ["bo", "grid"]}, r"planner\.search\.methods=.*: unknown \['grid'\]"),
        ("search", {"seeds": 0}, r"planner\.search\.seeds=0: must be >= 1"),
        ("search", {"sample": 3}, r"planner\.search: unknown keys \['sample'\]"),
        (
            "search",
            {"max_evaluations": {"p_robot": 0}},
            r"planner\.search\.max_evaluations\.p_robot=0: keys are",
        ),
        ("validity", {"clearance": -1.0}, r"validity\.clearance=-1\.0: must be >= 0"),
    ],
)
def test_bad_planner_blocks_name_the_field(block, values, message):
    cfg = compose_config("plan")
    robot = TendonRobot.from_config(cfg.robot)
    network = MixtureDensityNetwork(robot.n_tendons, 2, width=8, depth=1)
    risk = gaussian_risk(robot)
    env = Environment(trimesh.creation.box(extents=[0.6] * 3), free_space="cavity")
    planner = instantiate(cfg.planner, _convert_="all")
    planner[block] = {**planner[block], **values}
    with pytest.raises(ValueError, match=message):
        build_context(network, risk, env, robot, planner, None, {})
