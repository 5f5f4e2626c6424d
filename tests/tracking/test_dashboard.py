"""The dashboard check: ``mlflow server`` over a sweep's store, its pages in headless Chromium.

``make dashboard-check`` runs the slow test with screenshots into ``reports/dashboard/``
(``TDCR_DASHBOARD_DIR``); ``TDCR_DASHBOARD_STORE`` (with ``TDCR_DASHBOARD_SWEEP`` and
``TDCR_DASHBOARD_MODEL``) points it at a project's own store instead of the nano project.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.helpers.dashboard import check_dashboard, find_chromium, page_text, sweep_pages


def test_page_text_is_what_a_reader_sees():
    dom = "<html><script>var k09 = 1;</script><style>.k08{}</style><b>k01</b>&amp;<i> k02</i>"
    assert page_text(dom) == "k01 & k02"


def test_the_pages_name_the_sweep_its_children_and_the_model(tracker, network):
    from tdcr_mdn.tracking.registry import register_network

    parent = tracker.create_run("dash", {"tdcr.stage": "train-sweep"})
    tracker.log_params(parent, {"sweep_name": "dash"})
    kids = [tracker.create_run(f"k0{k}", {"tdcr.stage": "train"}, parent_id=parent) for k in (1, 2)]
    tracker.set_tags(parent, {"tdcr.selected_job": "k02"})
    with pytest.raises(ValueError, match="registry='tdcr-dash'"):
        sweep_pages(tracker.client, "dash", "tdcr-dash")
    register_network(tracker.client, network, run_id=kids[1], name="tdcr-dash")
    pages = {p.name: p for p in sweep_pages(tracker.client, "dash", "tdcr-dash")}
    assert pages["experiment"].expected == ["dash", "k01", "k02", "Model registry"]
    assert pages["experiment"].url.endswith("&workflowType=machine_learning")  # not GenAI
    assert kids[1] in pages["child-metrics"].url  # the selected child
    assert pages["registry"].expected == ["tdcr-dash"]
    with pytest.raises(ValueError, match="sweep='other'"):
        sweep_pages(tracker.client, "other", "tdcr-dash")


@pytest.mark.slow
def test_the_dashboard_shows_the_sweep_its_children_and_the_registered_model(
    tmp_path, tmp_path_factory, monkeypatch
):
    if find_chromium() is None:
        pytest.skip("no Chromium on PATH: `make dashboard-check` installs it (apt-get chromium)")
    store = os.environ.get("TDCR_DASHBOARD_STORE") or None
    sweep = os.environ.get("TDCR_DASHBOARD_SWEEP") or "n_components"
    model = os.environ.get("TDCR_DASHBOARD_MODEL") or ("tdcr-mdn" if store else "tdcr-mdn-nano")
    if store is None:
        from tests.helpers.nano_project import build_nano_project

        store = build_nano_project(tmp_path_factory.getbasetemp()).tracking_uri
    out = Path(os.environ.get("TDCR_DASHBOARD_DIR") or tmp_path / "dashboard")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", store)  # it wins over the argument
    pages = check_dashboard(store, out, sweep=sweep, registry=model)
    assert [p["name"] for p in pages] == ["experiment", "child-metrics", "registry"]
    for page in pages:
        assert page["missing"] == [], f"{page['name']} ({page['url']}): see {page['screenshot']}"
        assert Path(page["screenshot"]).stat().st_size > 10_000  # a drawn page, not a blank
