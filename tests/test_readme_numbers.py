"""The README's "What `make run` gives" block is written from the headline metrics."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tdcr_mdn.readme_numbers import (
    END,
    SOURCES,
    START,
    TEMPLATE,
    fill_block,
    read_headlines,
    render,
    template_pattern,
    update_readme,
)
from tests.helpers.paths import REPO_ROOT


def placeholders() -> dict[str, set[str]]:
    """``{source: keys}`` the template reads."""
    out: dict[str, set[str]] = {}
    for name, key in re.findall(r"\{(\w+)\.(\w+)[!:}]", TEMPLATE):
        out.setdefault(name, set()).add(key)
    return out


def fake_reports(root: Path, value: float = 0.25) -> Path:
    for name, keys in placeholders().items():
        path = root / SOURCES[name]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(dict.fromkeys(keys, value) | {"points": 4_436_383}))
    return root


def test_the_generator_fills_the_block_from_the_metrics_files(tmp_path: Path) -> None:
    reports = fake_reports(tmp_path / "reports")
    readme = tmp_path / "README.md"
    readme.write_text(f"# t\n\nbefore\n\n{START}\nold 20-task numbers\n{END}\n\nafter\n")
    block = update_readme(readme, reports)
    text = readme.read_text()
    assert "old 20-task numbers" not in text and text.startswith("# t\n\nbefore\n\n")
    assert text.endswith(f"{START}\n{block}\n{END}\n\nafter\n")
    assert "4.4 M points" in block and "calibration error 0.250" in block
    assert "{" not in block  # every placeholder filled
    assert render(read_headlines(reports)) == block


def test_a_missing_file_or_key_names_it(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"simulate_default\.json: run `make run`"):
        read_headlines(tmp_path)
    headlines = read_headlines(fake_reports(tmp_path))
    del headlines["plan"]["tasks_solved"]
    with pytest.raises(KeyError, match="tasks_solved"):
        render(headlines)
    with pytest.raises(ValueError, match="exactly one"):
        fill_block("no markers", "x")


def test_the_readme_block_is_the_template_filled() -> None:
    """Edit the template (tdcr_mdn.readme_numbers), not the README's block, then run
    `make readme-numbers`."""
    text = (REPO_ROOT / "README.md").read_text()
    (block,) = re.findall(re.escape(START) + r"\n(.*?)\n" + re.escape(END), text, re.DOTALL)
    assert template_pattern().fullmatch(block), "README's numbers block is not the template's"
    assert "{" not in block
    assert set(placeholders()) <= set(SOURCES)
