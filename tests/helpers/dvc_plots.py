"""dvc.yaml's top-level plots: the columns each plotted file must have."""

from __future__ import annotations

import os
from functools import cache

import yaml

from tests.helpers.paths import REPO_ROOT

# columns the custom templates (.dvc/plots/<name>.json) read beyond the plot's x and y
TEMPLATE_COLUMNS = {
    "nll_vs_k": {"selected"},  # the validation and test NLL are its y (DVC melts them)
    "coverage_by_model": {"model"},
}


# the pipelines whose top-level plots `dvc plots show` renders (the root's and the studies')
PIPELINES = ("dvc.yaml", "studies/paper/dvc.yaml", "studies/rao_2seg/dvc.yaml")


@cache
def plots() -> dict[str, dict]:
    """``{plot id: properties}`` of the ``plots:`` sections of :data:`PIPELINES`, each
    plotted file as a repository path (a dvc.yaml names them relative to its folder)."""
    out: dict[str, dict] = {}
    for pipeline in PIPELINES:
        folder = os.path.dirname(pipeline)
        for entry in yaml.safe_load((REPO_ROOT / pipeline).read_text()).get("plots", []):
            for name, props in entry.items():
                ys = {os.path.normpath(os.path.join(folder, f)): y for f, y in props["y"].items()}
                out[name] = {**props, "y": ys}
    return out


def needed_columns() -> dict[str, set[str]]:
    """``{plotted file (repository path): columns the plots of it read}``."""
    out: dict[str, set[str]] = {}
    for props in plots().values():
        for file, ys in props["y"].items():
            ys = [ys] if isinstance(ys, str) else ys
            extra = TEMPLATE_COLUMNS.get(props.get("template", ""), set())
            out.setdefault(file, set()).update({props["x"], *ys, *extra})
    return out
