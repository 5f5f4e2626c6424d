"""dvc.yaml's top-level plots: the columns each plotted file must have."""

from __future__ import annotations

from functools import cache

import yaml

from tests.helpers.paths import REPO_ROOT

# columns the custom templates (.dvc/plots/<name>.json) read beyond the plot's x and y
TEMPLATE_COLUMNS = {
    "nll_vs_k": {"selected"},  # the validation and test NLL are its y (DVC melts them)
    "coverage_by_model": {"model"},
}


@cache
def plots() -> dict[str, dict]:
    """``{plot id: properties}`` of dvc.yaml's ``plots:`` section."""
    entries = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["plots"]
    return {name: props for entry in entries for name, props in entry.items()}


def needed_columns() -> dict[str, set[str]]:
    """``{plotted file (repository path): columns the plots of it read}``."""
    out: dict[str, set[str]] = {}
    for props in plots().values():
        for file, ys in props["y"].items():
            ys = [ys] if isinstance(ys, str) else ys
            extra = TEMPLATE_COLUMNS.get(props.get("template", ""), set())
            out.setdefault(file, set()).update({props["x"], *ys, *extra})
    return out
