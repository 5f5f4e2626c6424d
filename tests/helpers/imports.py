"""The project's import graph, read from the source with ``ast`` (imports inside functions
count too); shared by the architecture and DVC tests."""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator
from functools import cache
from pathlib import Path

from tests.helpers.paths import REPO_ROOT

SRC = REPO_ROOT / "src"
PACKAGE = "tdcr_mdn"


@cache
def modules() -> dict[str, Path]:
    out = {}
    for file in sorted((SRC / PACKAGE).rglob("*.py")):
        parts = list(file.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = file
    return out


def imports_of(name: str) -> Iterator[tuple[str, int]]:
    """``(imported module, line)`` for every import in module ``name`` (relative resolved)."""
    file = modules()[name]
    package = name if file.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(file.read_text(encoding="utf-8"), str(file))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                head = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*head, base] if base else head)
            yield base, node.lineno
            for alias in node.names:
                yield f"{base}.{alias.name}", node.lineno


def internal(target: str) -> str | None:
    """The project module an import refers to (None for third-party imports)."""
    while target and target not in modules():
        target = target.rpartition(".")[0]
    return target or None


@cache
def graph() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {name: set() for name in modules()}
    for name in modules():
        for target, _ in imports_of(name):
            found = internal(target)
            if found and found != name and not name.startswith(found + "."):
                edges[name].add(found)
    return edges


def strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """Components with more than one node (Tarjan), i.e. the import cycles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in list(edges):
        if v not in index:
            visit(v)
    return out


def closure(roots: Iterable[str]) -> set[str]:
    """Every project module the ``roots`` import, directly or not (roots included)."""
    seen: set[str] = set()
    todo = [internal(r) for r in roots]
    while todo:
        name = todo.pop()
        if name is None or name in seen:
            continue
        seen.add(name)
        # a module's package __init__ runs first on import
        parent = name.rpartition(".")[0]
        todo += [parent] if parent else []
        todo += sorted(graph()[name])
    return seen


def module_file(name: str) -> Path:
    return modules()[name]
