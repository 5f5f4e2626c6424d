"""Every planning config instantiates: env/, planner/, bench/plan.yaml."""

import numpy as np
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from tdcr_mdn.bench.plan import run_benchmark
from tdcr_mdn.planning import StateValidity
from tests.helpers.paths import REPO_ROOT as REPO


def test_planner_config_builds_partial_planner_and_optimizer():
    cfg = OmegaConf.load(REPO / "conf" / "planner" / "prm_bo.yaml")
    plan = instantiate(cfg.prm, time_limit=5.0)
    optimize = instantiate(cfg.optimizer, n_iterations=2, n_candidates=16, radius=0.05)
    validity = StateValidity(lambda d: np.abs(d[:, 0] - 0.5) > 0.1, cfg.validity.resolution)
    lower, upper = np.zeros(2), np.ones(2)
    path = plan([0.1, 0.2], [0.2, 0.9], lower=lower, upper=upper, validity=validity)
    assert path.solved and len(path.waypoints) >= cfg.prm.n_waypoints
    result = optimize(
        path.waypoints,
        bound_fn=lambda d: np.full(len(np.atleast_2d(d)), 0.01),
        validity=validity,
        lower=lower,
        upper=upper,
    )
    assert result.n_evaluations <= 2 and result.final_bound <= result.initial_bound


def test_bench_plan_runs_on_a_small_problem():
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose(
            config_name="bench",
            overrides=[
                "bench=plan",
                "bench.n_configs=4",
                "bench.n_components=[2]",
                "bench.repeats=1",
                f"paths.root_dir={REPO}",
            ],
        )
    records = run_benchmark(cfg)
    cavity = [r for r in records if r["env"] == "cavity"]
    assert len(cavity) == 1 and cavity[0]["ms_per_config_cpu"] > 0
    assert {r["env"] for r in records} == {"cavity", "collapse", "effusion"}


def test_bench_plan_reports_absent_real_meshes_as_skipped(tmp_path):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose(
            config_name="bench",
            overrides=[
                "bench=plan",
                "bench.n_configs=2",
                "bench.n_components=[1]",
                "bench.repeats=1",
                f"paths.root_dir={tmp_path}",  # ../shared/data is not beside it
            ],
        )
    records = {r["env"]: r for r in run_benchmark(cfg)}
    assert "not found" in records["collapse"]["skipped"]
    assert "not found" in records["effusion"]["skipped"]
    assert records["cavity"]["ms_per_config_cpu"] > 0
