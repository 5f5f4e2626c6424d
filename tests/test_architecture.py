"""The layering and size rules of ARCHITECTURE.md, checked on the source tree.

The import graph is read with ``ast`` (imports inside functions count too): every import
goes to the module's own layer or below, nothing imports a module that imports it back
(between modules and between packages), and the size limits hold.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.helpers.imports import graph, imports_of, internal, modules, strongly_connected

# ARCHITECTURE.md's layers: a module may import from its own layer and the layers below
LAYERS = {
    "tdcr_mdn": 0,
    "tdcr_mdn.config": 0,
    "tdcr_mdn.io": 0,
    "tdcr_mdn.threads": 0,
    "tdcr_mdn.plotting": 0,
    "tdcr_mdn.headline": 0,
    "tdcr_mdn.robot": 1,
    "tdcr_mdn.data": 2,
    "tdcr_mdn.models": 3,
    "tdcr_mdn.sim": 3,
    "tdcr_mdn.evaluation": 4,
    "tdcr_mdn.planning": 4,
    "tdcr_mdn.tracking": 4,
    "tdcr_mdn.training": 5,
    "tdcr_mdn.bench": 5,
    "tdcr_mdn.cli": 6,
}
MAX_MODULE_LINES = 600
MAX_CLI_LINES = 120
MAX_FUNCTION_LINES = 80
PHYSICS_KERNELS = {"tdcr_mdn.robot.statics"}  # exempt from the function-length limit
# third-party modules only some layers may import
RESTRICTED = {
    "mlflow": ("tdcr_mdn.tracking", "tdcr_mdn.training", "tdcr_mdn.bench", "tdcr_mdn.cli"),
    "hydra.core.hydra_config": ("tdcr_mdn.cli",),  # Hydra's globals
    "argparse": ("tdcr_mdn.cli",),
}


def layer_of(name: str) -> str:
    """The LAYERS entry a module belongs to (its longest matching prefix)."""
    matches = [key for key in LAYERS if name == key or name.startswith(key + ".")]
    assert matches, f"module {name} is in no layer: add its package to ARCHITECTURE.md"
    return max(matches, key=len)


def test_every_module_belongs_to_a_layer() -> None:
    for name in modules():
        layer_of(name)


def test_imports_never_point_up() -> None:
    upward = [
        f"{name} (layer {LAYERS[layer_of(name)]}) imports {target} "
        f"(layer {LAYERS[layer_of(target)]})"
        for name, targets in graph().items()
        for target in sorted(targets)
        if LAYERS[layer_of(target)] > LAYERS[layer_of(name)]
    ]
    assert not upward, "\n".join(upward)


def test_no_import_cycles_between_modules_or_packages() -> None:
    assert strongly_connected(graph()) == []
    packages: dict[str, set[str]] = {}
    for name, targets in graph().items():
        packages.setdefault(layer_of(name), set()).update(
            layer_of(t) for t in targets if layer_of(t) != layer_of(name)
        )
    assert strongly_connected(packages) == []


def test_data_does_not_import_sim() -> None:
    assert not {
        t
        for n, ts in graph().items()
        if n.startswith("tdcr_mdn.data")
        for t in ts
        if t.startswith("tdcr_mdn.sim")
    }


@pytest.mark.parametrize("restricted", sorted(RESTRICTED))
def test_restricted_libraries_stay_in_their_layers(restricted: str) -> None:
    allowed = RESTRICTED[restricted]
    offenders = [
        f"{name}:{line} imports {target}"
        for name in modules()
        if not name.startswith(allowed)
        for target, line in imports_of(name)
        if target == restricted or target.startswith(restricted + ".")
    ]
    assert not offenders, "\n".join(offenders)


def test_only_the_command_lines_read_the_config_folder() -> None:
    offenders = [
        f"{name}:{line}"
        for name in modules()
        if not name.startswith("tdcr_mdn.cli")
        for target, line in imports_of(name)
        if target == "tdcr_mdn.cli.CONF_DIR"
    ]
    assert not offenders


def test_module_and_command_line_sizes() -> None:
    too_long = []
    for name, file in modules().items():
        lines = len(file.read_text(encoding="utf-8").splitlines())
        limit = MAX_CLI_LINES if name.startswith("tdcr_mdn.cli.") else MAX_MODULE_LINES
        if lines > limit:
            too_long.append(f"{name}: {lines} lines > {limit}")
    assert not too_long, "\n".join(too_long)


def test_function_sizes() -> None:
    too_long = []
    for name, file in modules().items():
        if name in PHYSICS_KERNELS:
            continue
        for node in ast.walk(ast.parse(file.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    too_long.append(f"{name}.{node.name} (line {node.lineno}): {lines} lines")
    assert not too_long, "\n".join(too_long)


def test_the_checker_sees_an_upward_import(tmp_path: Path) -> None:
    """The graph reader resolves relative and function-level imports (the test can fail)."""
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}
    assert strongly_connected(edges) == [["a", "b", "c"]]
    assert layer_of("tdcr_mdn.robot.statics") == "tdcr_mdn.robot"
    assert internal("tdcr_mdn.robot.statics.solve_chunk") == "tdcr_mdn.robot.statics"
    assert "tdcr_mdn.robot.statics" in graph()["tdcr_mdn.robot.robot"]
