"""How runs look in MLflow: one described machine-learning experiment per kind of work,
ad-hoc runs apart from the pipeline's, standard context tags, honest start and end times,
data sets as inputs."""

from __future__ import annotations

import re
import subprocess
import uuid
from pathlib import Path

import pytest
import yaml

from tdcr_mdn.tracking import experiments as X
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.lineage import split_digest, split_input
from tdcr_mdn.tracking.runs import (
    EXPERIMENT_KIND_TAG,
    ML_EXPERIMENT_KIND,
    NOTE_TAG,
    PACKAGE_DIR,
    Tracker,
    context_tags,
    describe_experiment,
)
from tests.helpers.configs import compose_config
from tests.helpers.paths import REPO_ROOT

# primary config -> its kind of work
KINDS = {
    "simulate": "simulate",
    "train": "sweeps",
    "evaluate": "evaluate",
    "plan": "plan",
    "plan_study": "plan",
    "bench": "bench",
    "risk": "risk",
    "train_risk": "risk",
}


@pytest.mark.parametrize("config", sorted(KINDS))
def test_each_kind_of_work_has_its_experiment_and_ad_hoc_runs_are_apart(config: str) -> None:
    kind = KINDS[config]
    assert compose_config(config).tracking.experiment == f"tdcr-mdn-adhoc/{kind}"
    pipeline = compose_config(config, f"tracking.project={X.PIPELINE_PROJECT}")
    assert pipeline.tracking.experiment == f"tdcr-mdn/{kind}"
    assert kind in X.EXPERIMENT_DESCRIPTIONS


def test_the_pipeline_commands_name_the_pipeline_experiments() -> None:
    stages = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]
    tracked = {"tdcr-simulate", "tdcr-train", "tdcr-evaluate", "tdcr-plan", "tdcr-risk"}
    tracked.add("tdcr-train-risk")
    for name, stage in stages.items():
        if stage["cmd"].split()[0] in tracked:
            assert f"tracking.project={X.PIPELINE_PROJECT}" in stage["cmd"].split(), name
    makefile = (REPO_ROOT / "Makefile").read_text()
    assert f"PIPELINE_TRACKING = tracking.project={X.PIPELINE_PROJECT}" in makefile
    commands = [  # the Makefile's tracked runs: benchmarks, the full risk run, the study
        line
        for line in makefile.replace("\\\n", " ").splitlines()
        if re.search(r"\$\(VENV\)/bin/tdcr-(bench|plan-study|risk) ", line)
    ]
    assert len(commands) == 6
    assert all("$(PIPELINE_TRACKING)" in line for line in commands), commands


def test_experiments_open_in_the_machine_learning_view_with_a_description(store) -> None:
    uri, artifacts = store
    name = f"tdcr-mdn-adhoc/evaluate-{uuid.uuid4().hex[:6]}"
    tracking = {"uri": uri, "experiment": name, "kind": "evaluate", "project": "tdcr-mdn-adhoc"}
    tracker = Tracker.from_config({**tracking, "artifact_location": str(artifacts)})
    tags = tracker.client.get_experiment(tracker.experiment_id).tags
    assert tags[EXPERIMENT_KIND_TAG] == ML_EXPERIMENT_KIND == "custom_model_development"
    assert tags[NOTE_TAG] == X.experiment_description("evaluate", "tdcr-mdn-adhoc")
    assert "Ad hoc" in tags[NOTE_TAG] and "Ad hoc" not in X.experiment_description(
        "evaluate", X.PIPELINE_PROJECT
    )
    # a kind and description set by hand (in the UI) are kept
    tracker.client.set_experiment_tag(tracker.experiment_id, NOTE_TAG, "mine")
    describe_experiment(tracker.client, tracker.experiment_id, "another")
    assert tracker.client.get_experiment(tracker.experiment_id).tags[NOTE_TAG] == "mine"


def test_runs_get_the_standard_context_tags(tracker) -> None:
    run = tracker.client.get_run(tracker.create_run("r", {T.STAGE: "evaluate"}))
    tags = run.data.tags
    for key in ("mlflow.source.name", "mlflow.source.type", "mlflow.user"):
        assert tags.get(key), key
    assert run.info.user_id == tags["mlflow.user"]
    head = subprocess.run(
        ["git", "-C", str(PACKAGE_DIR), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    if head.returncode == 0:  # the source is a git checkout
        assert tags["mlflow.source.git.commit"] == head.stdout.strip()
    assert "mlflow.runName" not in context_tags()


def test_a_run_starts_when_its_stage_started_and_ends_when_finished(tracker) -> None:
    run_id = tracker.create_run("r", {}, start_time=tracker.opened_ms)
    assert tracker.client.get_run(run_id).info.start_time == tracker.opened_ms
    tracker.finish(run_id)
    info = tracker.client.get_run(run_id).info
    assert info.end_time >= info.start_time
    found, created = tracker.find_or_create("q", {T.PLAN_KEY: "x"}, start_time=1234)
    assert created and tracker.client.get_run(found).info.start_time == 1234


def test_data_sets_are_run_inputs_once(tracker, tmp_path: Path) -> None:
    meta = {"arrays": {"points": {"sha256": "ab"}, "configs": {"sha256": "cd"}}, "counts": {}}
    split = split_input(tmp_path / "nano" / "train", meta, "training")
    assert split.dataset.name == "nano/train" and split.dataset.digest == split_digest(meta)
    run_id = tracker.create_run("r", {})
    tracker.log_inputs(run_id, [split])
    tracker.log_inputs(run_id, [split])
    (logged,) = tracker.client.get_run(run_id).inputs.dataset_inputs
    assert (logged.dataset.name, logged.dataset.digest) == ("nano/train", split_digest(meta))
    assert {t.key: t.value for t in logged.tags} == {"mlflow.data.context": "training"}
