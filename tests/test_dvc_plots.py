"""``dvc plots show`` renders every plot of dvc.yaml, offline (no CDN), with its title."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tdcr_mdn.dvc_plots import offline_page, render_svg, write_offline_page
from tests.helpers.dvc_plots import needed_columns, plots
from tests.helpers.dvc_repo import dvc, fresh_clone


def fake_plot_files(repo: Path) -> None:
    """Each plotted file with the columns the plots read, three rows of numbers (the
    ``selected`` column marks row 2, the ``model`` column names two curves)."""
    for file, columns in needed_columns().items():
        path = repo / file
        path.parent.mkdir(parents=True, exist_ok=True)
        names = sorted(columns)
        with open(path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(names)
            for model in ("a", "b"):
                for i in (1, 2, 3):
                    values = {c: 0.1 * i for c in names}
                    values |= {"selected": int(i == 2), "model": model, "n_components": i}
                    writer.writerow([values[c] for c in names])


@pytest.fixture(scope="module")
def repo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    repo = fresh_clone(tmp_path_factory.mktemp("plots"))
    fake_plot_files(repo)
    return repo


def test_every_plot_renders_offline_with_its_title(repo: Path) -> None:
    shown = json.loads(dvc(repo, "plots", "show", "--json"))["data"]
    assert set(shown) == set(plots())
    for name, (entry, *_) in shown.items():
        svg = render_svg(entry["content"])  # vl-convert: no browser, no network
        title = plots()[name]["title"]
        assert title.split(":")[0] in svg, name
        assert plots()[name]["x_label"].split(" ")[0] in svg, name
    nll = render_svg(shown["nll_vs_k"][0]["content"])
    assert "selected" in nll and "val_nll" in nll and "test_nll" in nll


def test_the_offline_page_loads_nothing_from_the_network(repo: Path, tmp_path: Path) -> None:
    page = write_offline_page(tmp_path / "page.html")
    assert "{plot_divs}" in page.read_text() and "<script src" not in offline_page()
    dvc(repo, "plots", "show", "--html-template", str(page), "-o", str(tmp_path / "out"))
    html = (tmp_path / "out" / "index.html").read_text()
    assert "vegaEmbed(" in html and "<script src" not in html and "cdn." not in html
