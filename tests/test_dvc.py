"""dvc.yaml matches the code and configs each stage really uses.

For every stage, the source files it depends on are the import closure of its command line
plus the modules its composed config instantiates (``_target_``); its code deps must be
exactly those (a folder stands for all of its modules, so it may be listed only when the
stage imports every one of them). Its params must name every config file the command
composes, and a primary config listed by key must list every key that changes outputs.
"""

from __future__ import annotations

import shlex
import tomllib
from collections.abc import Iterator
from functools import cache
from pathlib import Path
from typing import Any

import pytest
import yaml
from omegaconf import OmegaConf

from tests.helpers.configs import compose_config
from tests.helpers.imports import SRC, closure, internal, modules
from tests.helpers.paths import CONF_DIR, REPO_ROOT

# keys of the primary configs that never change a stage's outputs (logging, speed, forcing)
NOT_OUTPUT_KEYS = {"defaults", "threads", "progress", "force", "registry", "hydra", "tracking"}
# groups whose files are not params: where files go, the tracker, Hydra's own settings
NOT_PARAM_GROUPS = ("paths", "tracking", "hydra", "logger", "schema")


@cache
def stages() -> dict[str, dict[str, Any]]:
    return yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]


@cache
def console_scripts() -> dict[str, str]:
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    return {name: target.split(":")[0] for name, target in project["scripts"].items()}


def command(stage: str) -> tuple[str, list[str]]:
    """The stage's app module and its config overrides (Hydra's own flags left out)."""
    script, *args = shlex.split(stages()[stage]["cmd"])
    overrides = [a for a in args if not a.startswith("-") and not a.startswith("hydra")]
    return console_scripts()[script], overrides


def composed(stage: str) -> Any:
    module, overrides = command(stage)
    name = module.rsplit(".", 1)[-1]
    return compose_config(name, *overrides, hydra=True)


def targets(node: Any) -> Iterator[str]:
    """Every ``_target_`` of the project's code in a config tree."""
    if isinstance(node, dict):
        target = node.get("_target_")
        if isinstance(target, str) and target.startswith("tdcr_mdn."):
            yield target
        for value in node.values():
            yield from targets(value)
    elif isinstance(node, list):
        for value in node:
            yield from targets(value)


def used_files(stage: str) -> set[Path]:
    module, _ = command(stage)
    cfg = OmegaConf.to_container(composed(stage), resolve=False)
    roots = {module, *(internal(t) for t in targets(cfg))}
    return {modules()[m] for m in closure(r for r in roots if r)}


def expected_deps(files: set[Path]) -> list[str]:
    """Folders whose every module is used, and the other used files one by one."""
    out: list[str] = []
    folders = sorted({f.parent for f in files}, key=lambda p: len(p.parts))
    covered: set[Path] = set()
    for folder in folders:
        if any(folder.is_relative_to(c) for c in covered):
            continue
        inside = set(folder.rglob("*.py"))
        if inside <= files and folder != SRC / "tdcr_mdn":
            covered.add(folder)
            out.append(str(folder.relative_to(REPO_ROOT)))
    for file in sorted(files):
        if not any(file.is_relative_to(c) for c in covered):
            out.append(str(file.relative_to(REPO_ROOT)))
    return sorted(out)


@pytest.mark.parametrize("stage", sorted(stages()))
def test_code_deps_are_what_the_stage_imports(stage: str) -> None:
    listed = sorted(str(d) for d in stages()[stage]["deps"] if str(d).startswith("src/"))
    want = expected_deps(used_files(stage))
    assert listed == want, f"{stage}: deps should list exactly\n" + "\n".join(
        f"      - {d}" for d in want
    )


@pytest.mark.parametrize("stage", sorted(stages()))
def test_params_name_every_config_the_command_composes(stage: str) -> None:
    cfg = composed(stage)
    module, _ = command(stage)
    files = {f"conf/{module.rsplit('.', 1)[-1]}.yaml"}
    for choice, option in cfg.hydra.runtime.choices.items():
        group = str(choice).split("@")[0].lstrip("/")  # "env@envs.cavity": group env
        if option is None or group.split("/")[0] in NOT_PARAM_GROUPS:
            continue
        path = CONF_DIR / group / f"{option}.yaml"
        if path.is_file():
            files.add(str(path.relative_to(REPO_ROOT)))
    params = {next(iter(p)) if isinstance(p, dict) else p for p in stages()[stage]["params"]}
    assert files <= params, f"{stage}: params lack {sorted(files - params)}"
    assert all((REPO_ROOT / p).is_file() for p in params), f"{stage}: a params file is missing"


@pytest.mark.parametrize("stage", sorted(stages()))
def test_primary_configs_listed_by_key_list_every_output_key(stage: str) -> None:
    for entry in stages()[stage]["params"]:
        if not isinstance(entry, dict):
            continue
        ((path, keys),) = entry.items()
        if not keys:  # the whole file
            continue
        in_file = set(yaml.safe_load((REPO_ROOT / path).read_text())) - NOT_OUTPUT_KEYS
        assert in_file <= set(keys), f"{stage}: {path} keys {sorted(in_file - set(keys))}"
        assert set(keys) <= in_file, f"{stage}: {path} has no keys {sorted(set(keys) - in_file)}"
