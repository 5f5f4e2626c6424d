"""tdcr-bench plan: the bound's time per configuration on the shipped environments."""

from __future__ import annotations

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
        f"paths.root_dir={REPO}",
    )
    assert cfg.bench.run._target_ == "tdcr_mdn.bench.plan.run_benchmark"
    records = instantiate(cfg.bench.run)
    cavity = [r for r in records if r["env"] == "cavity"]
    assert len(cavity) == 1 and cavity[0]["ms_per_config_cpu"] > 0
    assert {r["env"] for r in records} == {"cavity", "collapse", "effusion"}


def test_bench_plan_reports_absent_real_meshes_as_skipped(tmp_path):
    cfg = compose_config(
        "bench",
        "bench=plan",
        "bench.run.n_configs=2",
        "bench.run.n_components=[1]",
        "bench.run.repeats=1",
        f"paths.root_dir={tmp_path}",  # ../shared/data is not beside it
    )
    records = {r["env"]: r for r in instantiate(cfg.bench.run)}
    assert "not found" in records["collapse"]["skipped"]
    assert "not found" in records["effusion"]["skipped"]
    assert records["cavity"]["ms_per_config_cpu"] > 0
