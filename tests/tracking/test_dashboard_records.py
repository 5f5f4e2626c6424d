"""The nano project as the MLflow dashboard shows it: experiments per kind of work, the
sweep's parent metrics, the selected child and its registered version, data-set inputs,
stage links and run times (built once per session by ``tests.helpers.nano_project``)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from tdcr_mdn.io import sha256_json
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.runs import PACKAGE_DIR
from tdcr_mdn.training.sweep import CHAMPION
from tests.helpers.nano_project import NanoProject, build_nano_project

pytestmark = pytest.mark.slow
REGISTRY = "tdcr-mdn-nano"


@pytest.fixture(scope="module")
def nano(tmp_path_factory: pytest.TempPathFactory) -> NanoProject:
    return build_nano_project(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="module")
def client(nano: NanoProject) -> MlflowClient:
    return MlflowClient(nano.tracking_uri)


def runs_of(client: MlflowClient, experiment: str, stage: str) -> list:
    exp = client.get_experiment_by_name(experiment)
    assert exp is not None, f"no experiment {experiment}"
    return client.search_runs([exp.experiment_id], f"tags.`{T.STAGE}` = '{stage}'")


def test_runs_land_in_their_kinds_ad_hoc_experiments(nano, client) -> None:
    names = {e.name for e in client.search_experiments()}
    assert {"tdcr-mdn-adhoc/simulate", "tdcr-mdn-adhoc/sweeps"} <= names
    assert "tdcr-mdn-adhoc/evaluate" in names
    assert not any(n.startswith("tdcr-mdn/") or n == "tdcr-mdn" for n in names), names
    for name in names - {"Default"}:
        tags = client.get_experiment_by_name(name).tags
        assert tags["mlflow.experimentKind"] == "custom_model_development", name
        assert tags["mlflow.note.content"], name


def test_every_stage_run_has_context_tags(nano, client) -> None:
    head = subprocess.run(
        ["git", "-C", str(PACKAGE_DIR), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    for experiment, stage in [
        ("tdcr-mdn-adhoc/simulate", "simulate"),
        ("tdcr-mdn-adhoc/sweeps", "train-sweep"),
        ("tdcr-mdn-adhoc/sweeps", "train"),
        ("tdcr-mdn-adhoc/evaluate", "evaluate"),
    ]:
        for run in runs_of(client, experiment, stage):
            tags = run.data.tags
            assert tags.get("mlflow.source.name") and tags.get("mlflow.user"), stage
            assert tags.get("mlflow.source.type") == "LOCAL", stage
            if head.returncode == 0:
                assert tags["mlflow.source.git.commit"] == head.stdout.strip(), stage


def spans(runs: list, moment_ms: float) -> bool:
    """Some run of ``runs`` was running at ``moment_ms`` (other tests of the session may add
    runs of the same stage to the nano project; the one that wrote a file must span it)."""
    return any(r.info.start_time <= moment_ms <= r.info.end_time for r in runs)


def build_evaluation(nano, client):
    """The evaluation run of the nano project's build (other tests may add more)."""
    return client.get_run(nano.evaluation["run_id"])


def test_simulate_and_evaluate_runs_span_their_stage(nano, client) -> None:
    simulations = runs_of(client, "tdcr-mdn-adhoc/simulate", "simulate")
    written = (nano.root / "reports" / "simulate_nano.json").stat().st_mtime * 1000
    assert simulations and spans(simulations, written)
    evaluations = runs_of(client, "tdcr-mdn-adhoc/evaluate", "evaluate")
    files = [Path(f) for k, f in nano.evaluation["files"].items() if k != "metrics"]
    first = min(f.stat().st_mtime for f in files) * 1000  # written before the run is logged
    assert evaluations and spans(evaluations, first)


def test_parent_metrics_are_per_job_and_selected(nano, client) -> None:
    parent = client.get_run(nano.sweep["parent_run_id"])
    metrics, jobs = parent.data.metrics, nano.sweep["jobs"]
    assert not [k for k in metrics if k.startswith("sweep/")], "step = K curves are gone"
    for name, job in jobs.items():
        assert metrics[f"val_nll/{name}"] == pytest.approx(job["val_nll"])
        assert metrics[f"test_nll/{name}"] == pytest.approx(job["test_nll"])
        assert f"effective_k/{name}" in metrics
    selection = nano.sweep["selection"]
    assert metrics["selected/n_components"] == selection["n_components"]
    assert metrics["selected/val_nll"] == pytest.approx(selection["val_nll"])
    children = sorted(j["run_id"] for j in jobs.values())
    note = parent.data.tags["mlflow.note.content"]  # the run's description: the compare link
    assert "#/compare-runs?runs=" in note and all(c in note for c in children)
    for key in ("val_nll/k01", "selected/val_nll"):
        (point,) = client.get_metric_history(parent.info.run_id, key)  # one value, no steps
        assert point.step == 0


def test_the_selected_child_is_tagged_and_registered_as_champion(nano, client) -> None:
    selected = nano.sweep["selection"]["job"]
    children = runs_of(client, "tdcr-mdn-adhoc/sweeps", "train")
    by_name = {r.info.run_name: r for r in children}
    assert set(by_name) == set(nano.sweep["jobs"])
    for name, run in by_name.items():
        assert run.data.tags[T.SELECTED] == str(name == selected).lower()
        assert run.data.params["n_components"] == str(nano.sweep["jobs"][name]["n_components"])
        assert run.data.metrics["val_nll"] == pytest.approx(nano.sweep["jobs"][name]["val_nll"])
    champion = client.get_model_version_by_alias(REGISTRY, CHAMPION)
    assert champion.run_id == by_name[selected].info.run_id  # registered from the child
    assert str(champion.version) == str(nano.sweep["registered"]["version"])
    assert selected in champion.description and champion.tags["job"] == selected
    assert client.get_registered_model(REGISTRY).description
    child = client.get_run(champion.run_id).info
    assert child.status == "FINISHED" and child.end_time >= child.start_time


def test_train_and_evaluate_runs_log_their_data_sets(nano, client) -> None:
    for run in runs_of(client, "tdcr-mdn-adhoc/sweeps", "train"):
        inputs = {i.dataset.name: i for i in run.inputs.dataset_inputs}
        assert set(inputs) == {"nano/train", "nano/test"}
        for split in ("train", "test"):
            meta = (nano.root / "data" / "nano" / split / "meta.json").read_text()
            arrays = json.loads(meta)["arrays"]
            digest = sha256_json({k: v["sha256"] for k, v in sorted(arrays.items())})[:16]
            assert inputs[f"nano/{split}"].dataset.digest == digest
    evaluation = build_evaluation(nano, client)
    contexts = {
        i.dataset.name: {t.key: t.value for t in i.tags}["mlflow.data.context"]
        for i in evaluation.inputs.dataset_inputs
    }
    assert contexts == {"nano/test": "evaluation", "nano/train": "model-training"}


def test_the_evaluation_names_its_model_version_sweep_and_data(nano, client) -> None:
    evaluation = build_evaluation(nano, client)
    tags = evaluation.data.tags
    version = nano.sweep["registered"]["version"]
    assert tags[T.MODEL_VERSION] == f"{REGISTRY}/{version}"
    assert CHAMPION in tags[T.MODEL_ALIASES].split(",")
    assert tags[T.SWEEP] == nano.sweep["sweep"]
    assert tags[T.SWEEP_PARENT] == nano.sweep["parent_run_id"]
    model_run = client.get_run(tags[T.MODEL_RUN])
    assert tags[T.MODEL_DATA_SHA] == model_run.data.params["data.sha256"]
    assert model_run.info.run_name == nano.sweep["selection"]["job"]
