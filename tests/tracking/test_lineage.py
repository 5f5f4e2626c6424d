"""A stage's run names the model it used: registered version and alias, sweep, training run
and data; the model's training data become its inputs."""

from __future__ import annotations

from pathlib import Path

from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.artifacts import ModelRef
from tdcr_mdn.tracking.lineage import link_model, model_links, split_input
from tdcr_mdn.tracking.registry import register_from_run

META = {"arrays": {"points": {"sha256": "ab"}}, "counts": {"n_configs": 6}}


def test_plan_runs_of_two_models_are_told_apart(tracker, network, tmp_path: Path) -> None:
    parent = tracker.create_run("n_components", {T.STAGE: "train-sweep"})
    tracker.log_params(parent, {"sweep_name": "n_components"})
    name = f"tdcr-mdn-links-{tracker.experiment_id}"
    children = {}
    for job, sha in (("k01", "aaaa"), ("k02", "bbbb")):
        child = tracker.create_run(job, {T.STAGE: "train"}, parent_id=parent)
        tracker.log_params(child, {"data.sha256": sha})
        tracker.log_inputs(child, [split_input(tmp_path / "nano" / "train", META, "training")])
        tracker.finish(child)
        register_from_run(tracker.client, network, run_id=child, name=name, alias="champion")
        children[job] = child
    # the champion is k02's version 2; version 1 (k01) has no alias any more
    links = model_links(tracker.client, f"models:/{name}@champion", None, None)
    assert links[T.MODEL_VERSION] == f"{name}/2" and links[T.MODEL_ALIASES] == "champion"
    assert links[T.MODEL_RUN] == children["k02"] and links[T.SWEEP_PARENT] == parent
    assert (links[T.SWEEP], links[T.MODEL_DATA_SHA]) == ("n_components", "bbbb")
    # a model given as a file of k01's job: found through its run
    file_links = model_links(tracker.client, "/m/k01/mdn.pt", children["k01"], None)
    assert file_links[T.MODEL_VERSION] == f"{name}/1" and T.MODEL_ALIASES not in file_links
    assert file_links[T.MODEL_DATA_SHA] == "aaaa" and file_links[T.SWEEP] == "n_components"

    plans = []
    for ref in (
        ModelRef(f"models:/{name}@champion"),
        ModelRef("/m/k01/mdn.pt", "k01", children["k01"]),
    ):
        run_id = tracker.create_run("plan-cavity", {T.STAGE: "plan"})
        link_model(tracker, run_id, ref)
        plans.append(tracker.client.get_run(run_id))
    a, b = (p.data.tags for p in plans)
    assert a[T.MODEL_VERSION] != b[T.MODEL_VERSION] and a[T.MODEL_DATA_SHA] != b[T.MODEL_DATA_SHA]
    (used,) = plans[0].inputs.dataset_inputs
    assert used.dataset.name == "nano/train"
    assert {t.key: t.value for t in used.tags} == {"mlflow.data.context": "model-training"}


def test_links_without_a_store_or_registry_keep_what_is_known(tracker) -> None:
    assert model_links(None, "/m/mdn.pt", "r", "p") == {
        T.MODEL_URI: "/m/mdn.pt",
        T.MODEL_RUN: "r",
        T.SWEEP_PARENT: "p",
    }
    links = model_links(tracker.client, "/m/mdn.pt", "no-such-run", None)
    assert links == {T.MODEL_URI: "/m/mdn.pt", T.MODEL_RUN: "no-such-run"}
