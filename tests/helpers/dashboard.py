"""The MLflow dashboard as a user sees it: ``mlflow server`` on a store, pages in Chromium.

(A test helper: ``make dashboard-check`` runs ``tests/tracking/test_dashboard.py``.)

:func:`check_dashboard` starts ``mlflow server`` on ``127.0.0.1`` (a free port, one
worker) over the store, loads three pages of the MLflow UI in headless Chromium and returns
what each page shows:

* ``experiment``: the sweep's experiment, its runs sorted by name (MLflow nests children
  under a collapsed parent only in its default order), which must show the sweep's parent
  and every child;
* ``child-metrics``: the metric page of the selected child's (else the first child's)
  ``val/nll`` against the epoch, which must show the run's name, the metric and its table
  of steps;
* ``registry``: the registered models, which must show the sweep's model.

Each page is rendered once (``--dump-dom`` and ``--screenshot`` together) with a virtual
time budget, the time the single-page app gets to fetch and draw; screenshots and the
rendered HTML go to the output folder. Chromium comes from the system (Debian package
``chromium``; ``make dashboard-check`` installs it).
"""

from __future__ import annotations

import contextlib
import html
import json
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mlflow.tracking import MlflowClient

from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.runs import open_store

log = logging.getLogger(__name__)

__all__ = ["DashboardPage", "check_dashboard", "find_chromium", "page_text", "serve"]

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
INSTALL_HINT = (
    "install Chromium (Debian/Ubuntu: apt-get install chromium; or run make dashboard-check)"
)
SERVER_START_S = 300.0  # mlflow server on a busy machine takes a minute to answer
PAGE_BUDGET_MS = 40_000  # virtual time the single-page app gets to fetch and draw a page
PAGE_TIMEOUT_S = 240.0
WINDOW = "1600,1000"
METRIC = "val/nll"  # the curve the child's metric page must show
BY_NAME = urllib.parse.quote("tags.`mlflow.runName`", safe="")  # the UI's "Run Name" order
# MLflow 3's UI opens in its GenAI view unless told otherwise (the experiment kind tag picks
# the runs table, this query parameter the "Model training" side of the workflow switch)
ML_VIEW = "workflowType=machine_learning"


@dataclass
class DashboardPage:
    """One page of the MLflow UI: what it must show and what it did not."""

    name: str
    url: str
    expected: list[str]
    missing: list[str] = field(default_factory=list)
    screenshot: str | None = None


def find_chromium() -> str | None:
    """The Chromium (or Chrome) executable on ``PATH``, or None."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def free_port() -> int:
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@contextlib.contextmanager
def serve(tracking_uri: str, *, log_file: Path, timeout: float = SERVER_START_S) -> Iterator[str]:
    """``mlflow server`` over ``tracking_uri`` on 127.0.0.1 for the block; yields its URL.

    The server's output goes to ``log_file``; one that does not answer ``/health`` within
    ``timeout`` seconds, or exits, raises RuntimeError naming the log.
    """
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    command = [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", tracking_uri]
    command += ["--host", "127.0.0.1", "--port", str(port), "--workers", "1"]
    log_file.parent.mkdir(parents=True, exist_ok=True)
    with open(log_file, "wb") as out:
        env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
        process = subprocess.Popen(
            command, stdout=out, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
        try:
            _wait_until_up(process, url, timeout, log_file)
            yield url
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGTERM)  # the server and its workers
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()


def _wait_until_up(process: subprocess.Popen, url: str, timeout: float, log_file: Path) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"mlflow server exited with {process.returncode}: see {log_file}")
        try:
            with urllib.request.urlopen(url + "/health", timeout=5):
                return
        except (urllib.error.URLError, OSError):
            time.sleep(1.0)
    raise RuntimeError(f"mlflow server at {url} did not answer within {timeout:g} s: {log_file}")


def page_text(dom: str) -> str:
    """The visible text of a rendered page (scripts and styles dropped, spaces collapsed)."""
    dom = re.sub(r"<(script|style)\b.*?</\1>", " ", dom, flags=re.S | re.I)
    return html.unescape(re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", dom))).strip()


def render(chromium: str, url: str, screenshot: Path, *, budget_ms: int = PAGE_BUDGET_MS) -> str:
    """The DOM of ``url`` after ``budget_ms`` of virtual time; its screenshot to ``screenshot``."""
    command = [
        chromium,
        "--headless",
        "--no-sandbox",  # CI runs as root, where Chromium's sandbox refuses to start
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        f"--window-size={WINDOW}",
        f"--virtual-time-budget={budget_ms}",
        f"--screenshot={screenshot}",
        "--dump-dom",
        url,
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=PAGE_TIMEOUT_S)
    if done.returncode != 0 or not done.stdout.strip():
        tail = done.stderr.strip().splitlines()[-5:]
        raise RuntimeError(f"{chromium} could not render {url} ({done.returncode}): {tail}")
    return done.stdout


def metric_page(run_id: str, experiment_id: str, metric: str) -> str:
    """The MLflow UI's page of one metric of one run, against the step (its route)."""
    as_json = {
        "runs": [run_id],
        "metric": metric,
        "experiments": [experiment_id],
        "plot_metric_keys": [metric],
        "plot_layout": {},
        "deselected_curves": [],
        "last_linear_y_axis_range": [],
    }
    plain = {"x_axis": "step", "y_axis_scale": "linear", "line_smoothness": "1"}
    query = [f"{k}={urllib.parse.quote(json.dumps(v), safe='')}" for k, v in as_json.items()]
    query += [f"{k}={v}" for k, v in plain.items()] + ["show_point=true"]
    return f"#/metric/{urllib.parse.quote(metric, safe='')}?{'&'.join(query)}"


def sweep_pages(client: Any, sweep: str, registry: str) -> list[DashboardPage]:
    """The pages that must show the newest sweep ``sweep``'s parent, its children and the
    registered model ``registry`` (ValueError naming what the store lacks)."""
    experiments = [e.experiment_id for e in client.search_experiments()]
    parents = client.search_runs(
        experiments,
        filter_string=f"tags.`{T.STAGE}` = 'train-sweep' and params.sweep_name = '{sweep}'",
        order_by=["attributes.start_time DESC"],
        max_results=1,
    )
    if not parents:
        raise ValueError(
            f"sweep={sweep!r}: the store has no sweep parent run with that sweep_name (run "
            "`tdcr-train -m ...` against this store first, or name another sweep)"
        )
    parent = parents[0]
    children = client.search_runs(
        [parent.info.experiment_id],
        filter_string=f"tags.`{T.MLFLOW_PARENT}` = '{parent.info.run_id}'",
    )
    if not children:
        raise ValueError(f"sweep={sweep!r}: its parent {parent.info.run_id} has no children")
    names = sorted(c.info.run_name for c in children)
    chosen = parent.data.tags.get(T.SELECTED_JOB)
    child = next((c for c in children if c.info.run_name == chosen), None)
    child = child or min(children, key=lambda c: c.info.run_name)
    if not client.search_model_versions(f"name = '{registry}'"):
        raise ValueError(f"registry={registry!r}: the store has no such registered model")
    exp = parent.info.experiment_id
    return [
        DashboardPage(
            "experiment",
            f"#/experiments/{exp}/runs?orderByKey={BY_NAME}&orderByAsc=true&{ML_VIEW}",
            # the machine-learning view's sidebar has "Model registry" (the GenAI one has not)
            [parent.info.run_name, *names, "Model registry"],
        ),
        DashboardPage(
            "child-metrics",
            metric_page(child.info.run_id, exp, METRIC),
            [child.info.run_name, METRIC, "(step="],  # the curve's table: latest, min, max
        ),
        DashboardPage("registry", "#/models", [registry]),
    ]


def check_dashboard(
    tracking_uri: str,
    out_dir: str | os.PathLike[str],
    *,
    sweep: str,
    registry: str,
    chromium: str | None = None,
    pages: Sequence[DashboardPage] | None = None,
) -> list[dict[str, Any]]:
    """Serve the store, render the sweep's pages (:func:`sweep_pages`) into ``out_dir``
    (``<page>.png``, ``<page>.html``, ``mlflow-server.log``); return each page's record,
    whose ``missing`` lists what it did not show.

    Raises:
        FileNotFoundError: no Chromium (naming how to install it).
    """
    chromium = chromium or find_chromium()
    if chromium is None:
        raise FileNotFoundError(
            f"no Chromium on PATH ({', '.join(CHROMIUM_NAMES)}): {INSTALL_HINT}"
        )
    uri = open_store(tracking_uri)  # a copied store's artifact locations are re-pointed first
    pages = list(pages) if pages is not None else sweep_pages(MlflowClient(uri), sweep, registry)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with serve(uri, log_file=out / "mlflow-server.log") as base:
        for page in pages:
            shot = out / f"{page.name}.png"
            dom = render(chromium, f"{base}/{page.url}", shot)
            (out / f"{page.name}.html").write_text(dom)
            text = page_text(dom)
            page.missing = [want for want in page.expected if want not in text]
            page.screenshot = str(shot)
            log.info("dashboard page %s: missing %s", page.name, page.missing or "nothing")
    return [asdict(page) for page in pages]
