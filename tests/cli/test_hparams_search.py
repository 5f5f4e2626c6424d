"""tdcr-train -m hparams_search=mdn_optuna: an Optuna search beside the K sweep.

The config composes to Optuna's sweeper with a resumable SQLite study named after the sweep;
the app returns the job's validation NLL; trials get job names of their own; end to end, a
nano search makes one MLflow parent with a child per trial, and running it again continues
the same study and parent.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from tdcr_mdn.cli.train import DEFAULT_METRIC, objective
from tdcr_mdn.data.toy import write_toy_dataset
from tdcr_mdn.training.job import job_config, job_name
from tdcr_mdn.training.sweep import ParentRun, swept_keys_of
from tests.helpers.configs import TINY_TRAINING, compose_config
from tests.helpers.paths import CONF_DIR

# optuna 2.10 (hydra-optuna-sweeper 1.3) uses SQLAlchemy 1.x APIs that 2.x deprecates
pytestmark = pytest.mark.filterwarnings("ignore::sqlalchemy.exc.SADeprecationWarning")

SEARCHED = [
    "model.width",
    "model.depth",
    "model.optimizer.lr",
    "model.optimizer.weight_decay",
    "datamodule.batch_size",
]


def search_config(*overrides: str):
    return compose_config("train", "hparams_search=mdn_optuna", *overrides, hydra=True)


def test_search_composes_optuna_with_a_study_beside_the_mlflow_store(tmp_path: Path) -> None:
    cfg = search_config(f"paths.root_dir={tmp_path}")
    sweeper = cfg.hydra.sweeper
    assert sweeper._target_.endswith("optuna_sweeper.OptunaSweeper")
    assert str(cfg.hydra.mode) == "RunMode.MULTIRUN"
    assert cfg.sweep_name == "mdn_optuna" and sweeper.study_name == "mdn_optuna"
    assert sweeper.direction == "minimize" and cfg.optimized_metric == DEFAULT_METRIC
    assert sweeper.storage._target_ == "tdcr_mdn.cli.optuna_storage.rdb_storage"
    assert sweeper.storage.url == f"sqlite:///{tmp_path}/optuna.db"
    assert cfg.tracking.uri == f"sqlite:///{tmp_path}/mlflow.db"  # the two stores side by side
    assert list(sweeper.params) == SEARCHED
    assert "model.n_components" not in sweeper.params  # K stays fixed
    # a search named otherwise keeps its own study
    assert search_config("sweep_name=other").hydra.sweeper.study_name == "other"


@pytest.mark.parametrize(
    "name", sorted(p.stem for p in (CONF_DIR / "hparams_search").glob("*.yaml"))
)
def test_every_search_option_is_an_optuna_study_of_its_own(tmp_path: Path, name: str) -> None:
    cfg = compose_config(
        "train", f"hparams_search={name}", f"paths.root_dir={tmp_path}", hydra=True
    )
    assert cfg.sweep_name == name and cfg.hydra.sweeper.study_name == name
    assert cfg.hydra.sweeper.params and cfg.optimized_metric
    storage = instantiate(cfg.hydra.sweeper.storage)
    assert type(storage).__name__ == "RDBStorage" and (tmp_path / "optuna.db").is_file()


def test_the_k_sweep_keeps_the_basic_sweeper() -> None:
    cfg = compose_config("train", "sweep=n_components", hydra=True)
    assert cfg.hydra.sweeper._target_.endswith("BasicSweeper")
    assert cfg.sweep_name == "n_components"
    assert dict(cfg.hydra.sweeper.params) == {"model.n_components": "range(1,11)"}


def test_search_space_as_optuna_reads_it() -> None:
    from hydra_plugins.hydra_optuna_sweeper._impl import create_params_from_overrides

    params = search_config().hydra.sweeper.params
    space, fixed = create_params_from_overrides([f"{k}={v}" for k, v in params.items()])
    assert not fixed
    assert space["model.width"].choices == (32, 64, 128, 256)
    assert space["model.depth"].choices == (2, 3, 4)
    lr = space["model.optimizer.lr"]
    assert type(lr).__name__ == "LogUniformDistribution" and (lr.low, lr.high) == (3e-4, 1e-2)
    assert 0.0 in space["model.optimizer.weight_decay"].choices
    assert space["datamodule.batch_size"].choices == (16, 32, 64)


def test_main_returns_the_jobs_validation_nll() -> None:
    result = {"metrics": {"best/val/nll": -9.5, "test/nll": -9.0}}
    assert objective(result, DEFAULT_METRIC) == -9.5
    assert isinstance(objective(result, DEFAULT_METRIC), float)
    assert objective(result, "test/nll") == -9.0
    assert objective({"job": "k05", "rank_zero": False}, DEFAULT_METRIC) is None
    with pytest.raises(ValueError, match=r"optimized_metric='val/acc'.*allowed.*best/val/nll"):
        objective(result, "val/acc")


def test_trials_get_job_names_of_their_own_and_keys_without_the_metric() -> None:
    cfg = search_config()
    params = OmegaConf.to_container(cfg.hydra.sweeper.params)
    parent = ParentRun(key="p", sweep_name="mdn_optuna", swept_keys=swept_keys_of([], params))
    assert parent.swept_keys == SEARCHED
    trial = ["model.width=64", "model.depth=3", "datamodule.batch_size=32"]
    a = compose_config("train", "hparams_search=mdn_optuna", *trial, "model.optimizer.lr=0.001")
    b = compose_config("train", "hparams_search=mdn_optuna", *trial, "model.optimizer.lr=0.0015")
    assert job_name(a, parent) == "k05-width=64-depth=3-lr=0.001-weight_decay=0.0-batch_size=32"
    assert job_name(a, parent) != job_name(b, parent)
    # what the sweeper minimises changes no job: it is not part of the job's key
    assert "optimized_metric" in a and "optimized_metric" not in job_config(a)
    # the K sweep's jobs keep their kXX names
    k_parent = ParentRun(key="q", sweep_name="n_components", swept_keys=["model.n_components"])
    assert job_name(compose_config("train", "model.n_components=3"), k_parent) == "k03"


def test_rdb_storage_keeps_a_study_for_the_next_run(tmp_path: Path) -> None:
    import optuna

    from tdcr_mdn.cli.optuna_storage import rdb_storage

    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    for _ in range(2):  # a second storage (the next run) finds the study of the first
        study = optuna.create_study(
            storage=rdb_storage(url), study_name="search", load_if_exists=True
        )
        trial = study.ask()
        study.tell(trial, trial.suggest_float("x", 0.0, 1.0))
    summaries = optuna.get_all_study_summaries(rdb_storage(url))
    assert [(s.study_name, s.n_trials) for s in summaries] == [("search", 2)]
    with pytest.raises(ValueError, match=r"hydra.sweeper.storage.url='optuna.db'.*sqlite:///"):
        rdb_storage("optuna.db")


# ---------------------------------------------------------------------- end to end
SEARCH = [
    *TINY_TRAINING,
    "trainer.max_epochs=2",
    "model.n_components=2",
    "registry.enabled=false",
    "hparams_search=mdn_optuna",
    "sweep_name=search_test",
    "hydra.sweeper.n_trials=2",
    # one random start-up trial: the second run's trials come from TPE, not a replay
    "hydra.sweeper.sampler.n_startup_trials=1",
    "model.width=choice(8,16)",
    "model.depth=choice(1,2)",
    "datamodule.batch_size=choice(8,16)",
]


def _search(root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0", "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false"}
    return subprocess.run(
        [sys.executable, "-m", "tdcr_mdn.cli.train", "-m", f"paths.root_dir={root}", *SEARCH],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=False,
    )


@pytest.mark.slow
def test_nano_search_end_to_end_then_resumed(tmp_path: Path, mlflow_uri: str) -> None:
    import optuna
    from mlflow.tracking import MlflowClient

    from tdcr_mdn.cli.optuna_storage import rdb_storage

    write_toy_dataset(tmp_path / "data" / "nano", n_train=24, n_test=4)
    client = MlflowClient(mlflow_uri)
    parents = []
    for run in (1, 2):
        proc = _search(tmp_path)
        assert proc.returncode == 0, proc.stderr[-3000:]
        report = json.loads((tmp_path / "reports" / "sweeps" / "search_test.json").read_text())
        assert report["sweep"] == "search_test"
        parents.append(report["parent_run_id"])
        study = optuna.load_study(
            study_name="search_test", storage=rdb_storage(f"sqlite:///{tmp_path}/optuna.db")
        )
        assert len(study.trials) == 2 * run  # the second run continued the study
    assert parents[0] == parents[1]  # ... and the MLflow parent
    summaries = optuna.get_all_study_summaries(rdb_storage(f"sqlite:///{tmp_path}/optuna.db"))
    assert [s.study_name for s in summaries] == ["search_test"]

    jobs = report["jobs"]
    on_disk = sorted(p.name for p in (tmp_path / "models" / "search_test").iterdir() if p.is_dir())
    assert sorted(jobs) == on_disk and len(jobs) >= 3  # distinct trials, distinct jobs
    assert all(name.startswith("k02-width=") for name in jobs)
    kids = client.search_runs(
        [client.get_run(parents[0]).info.experiment_id],
        filter_string=f"tags.`mlflow.parentRunId` = '{parents[0]}'",
    )
    assert sorted(r.info.run_name for r in kids) == on_disk
    assert all(r.info.status == "FINISHED" for r in kids)
    # Optuna was told each trial's validation NLL; the summary selects the best of them
    values = sorted(t.value for t in study.trials)
    assert sorted({round(v, 6) for v in values}) == sorted(
        {round(j["val_nll"], 6) for j in jobs.values()}
    )
    fine = [j["val_nll"] for j in jobs.values() if not j["collapsed"]]
    assert report["selection"]["val_nll"] == pytest.approx(min(fine))
    if not jobs[report["selection"]["job"]]["collapsed"]:
        assert report["selection"]["val_nll"] == pytest.approx(study.best_value)
    assert client.get_run(parents[0]).info.status == "FINISHED"


def test_a_rerun_search_draws_its_start_up_trials_again(tmp_path: Path) -> None:
    """The fixed seed: an interrupted search, run again, repeats its random start-up trials
    (whose finished jobs are skipped) before drawing new ones."""
    import optuna
    from hydra_plugins.hydra_optuna_sweeper._impl import create_params_from_overrides

    from tdcr_mdn.cli.optuna_storage import rdb_storage

    cfg = search_config(f"paths.root_dir={tmp_path}")
    space, _ = create_params_from_overrides(
        [f"{k}={v}" for k, v in cfg.hydra.sweeper.params.items()]
    )
    drawn = []
    for n_trials in (2, 3):  # an "interrupted" first run, then the same command again
        study = optuna.create_study(
            storage=instantiate(cfg.hydra.sweeper.storage),
            study_name=cfg.hydra.sweeper.study_name,
            sampler=instantiate(cfg.hydra.sweeper.sampler),
            load_if_exists=True,
        )
        for _ in range(n_trials):
            trial = study.ask()
            for name, distribution in space.items():
                trial._suggest(name, distribution)
            study.tell(trial, float(len(drawn)))
            drawn.append(trial.params)
    assert drawn[2:4] == drawn[0:2] and drawn[4] not in drawn[:4]
    study = optuna.load_study(
        study_name="mdn_optuna", storage=rdb_storage(cfg.hydra.sweeper.storage.url)
    )
    assert len(study.trials) == 5
