"""dvc.yaml matches the code and configs each stage really uses.

For every stage, the source files it depends on are the import closure of its command line
plus the modules its composed config instantiates (``_target_``); its code deps must be
exactly those (a folder stands for all of its modules, so it may be listed only when the
stage imports every one of them). Its params must name every config file the command
composes, and a primary config listed by key must list every key that changes outputs.
"""

from __future__ import annotations

import re
import shlex
import tomllib
from collections.abc import Iterator
from functools import cache
from pathlib import Path
from typing import Any

import pytest
import yaml
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from tdcr_mdn.headline import headline_path
from tests.helpers.configs import compose_config
from tests.helpers.dvc_plots import TEMPLATE_COLUMNS, needed_columns, plots
from tests.helpers.imports import SRC, closure, internal, modules
from tests.helpers.paths import CONF_DIR, REPO_ROOT

# keys of the primary configs that never change a stage's outputs (logging, speed, forcing)
NOT_OUTPUT_KEYS = {"defaults", "threads", "progress", "force", "registry", "hydra", "tracking"}
# groups whose files are not params: where files go, the tracker, Hydra's own settings
NOT_PARAM_GROUPS = ("paths", "tracking", "hydra", "logger", "schema")


# the root pipeline (`make run`) and the studies beside it (`make paper`, `make rao`), whose
# stages run in the repository's root (wdir ../..) and are checked by the same rules
STUDIES = {
    "studies/paper/dvc.yaml": "tdcr-mdn-paper",
    "studies/rao_2seg/dvc.yaml": "tdcr-mdn-rao_2seg",
}
PIPELINES = ("dvc.yaml", *STUDIES)


@cache
def pipeline(file: str) -> dict[str, dict[str, Any]]:
    return yaml.safe_load((REPO_ROOT / file).read_text())["stages"]


@cache
def stages() -> dict[str, dict[str, Any]]:
    """Every stage of :data:`PIPELINES` by name (the names are unique across them)."""
    out: dict[str, dict[str, Any]] = {}
    for file in PIPELINES:
        clash = set(out) & set(pipeline(file))
        assert not clash, f"{file}: stage names {sorted(clash)} are taken"
        out.update(pipeline(file))
    return out


@cache
def params_yaml() -> dict[str, Any]:
    """``params.yaml``: the keys ``dvc exp run -S`` sets, one block per stage."""
    return yaml.safe_load((REPO_ROOT / "params.yaml").read_text())


def rendered(stage: str) -> str:
    """The stage's command with DVC's ``${...}`` filled in from ``params.yaml``."""

    def value(match: re.Match[str]) -> str:
        node: Any = params_yaml()
        for part in match.group(1).split("."):
            node = node[part]
        return str(node)

    return re.sub(r"\$\{([\w.]+)\}", value, stages()[stage]["cmd"])


@cache
def console_scripts() -> dict[str, str]:
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    return {name: target.split(":")[0] for name, target in project["scripts"].items()}


def command(stage: str) -> tuple[str, list[str]]:
    """The stage's app module and its config overrides (Hydra's own flags left out)."""
    script, *args = shlex.split(rendered(stage))
    overrides = [a for a in args if not a.startswith("-") and not a.startswith("hydra")]
    return console_scripts()[script], overrides


def composed(stage: str) -> Any:
    """The stage's config (a sweep override such as ``model.n_components=range(1,11)``
    left out: it names the multirun's jobs, not one config)."""
    module, overrides = command(stage)
    parsed = OverridesParser.create().parse_overrides(overrides)
    plain = [o.input_line for o in parsed if not o.is_sweep_override()]
    return compose_config(module.rsplit(".", 1)[-1], *plain, hydra=True)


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
        if not keys or path == "params.yaml":  # the whole file; the -S keys (below)
            continue
        in_file = set(yaml.safe_load((REPO_ROOT / path).read_text())) - NOT_OUTPUT_KEYS
        assert in_file <= set(keys), f"{stage}: {path} keys {sorted(in_file - set(keys))}"
        assert set(keys) <= in_file, f"{stage}: {path} has no keys {sorted(set(keys) - in_file)}"


def leaves(node: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    for key, value in node.items():
        if isinstance(value, dict):
            yield from leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


@pytest.mark.parametrize("stage", sorted(stages()))
def test_every_params_yaml_key_is_passed_to_its_stage_as_a_hydra_override(stage: str) -> None:
    cmd = stages()[stage]["cmd"]
    used = set(re.findall(r"\$\{([\w.]+)\}", cmd))
    block = params_yaml().get(stage, {})
    want = {f"{stage}.{key}" for key, _ in leaves(block)}
    assert used == want, f"{stage}: cmd interpolates {sorted(used)}, params.yaml has {sorted(want)}"
    for key, _ in leaves(block):
        assert re.search(rf"(^|\s)'?{re.escape(key)}=\$\{{{stage}\.{re.escape(key)}\}}", cmd), (
            f"{stage}: cmd should pass {key}=${{{stage}.{key}}}"
        )
    listed = [p for p in stages()[stage]["params"] if isinstance(p, dict) and "params.yaml" in p]
    assert listed == ([{"params.yaml": [stage]}] if block else []), f"{stage}: params.yaml entry"


@pytest.mark.parametrize("stage", sorted(params_yaml()))
def test_params_yaml_holds_the_configs_defaults(stage: str) -> None:
    """``make run`` is the same with or without params.yaml: conf/ stays the one place a
    default is written."""
    module, overrides = command(stage)
    mine = {f"{key}=" for key, _ in leaves(params_yaml()[stage])}
    rest = [o for o in overrides if not any(o.startswith(k) for k in mine)]
    parsed = OverridesParser.create().parse_overrides(rest)
    cfg = compose_config(
        module.rsplit(".", 1)[-1],
        *(o.input_line for o in parsed if not o.is_sweep_override()),
        hydra=True,
    )
    sweep = cfg.hydra.sweeper.params or {}
    for key, value in leaves(params_yaml()[stage]):
        default = sweep[key] if key in sweep else OmegaConf.select(cfg, key, throw_on_missing=True)
        assert value == default, f"params.yaml {stage}.{key}={value!r}, conf/ says {default!r}"


def _paths(entries: list[Any] | None) -> list[str]:
    return [next(iter(e)) if isinstance(e, dict) else e for e in entries or []]


# stages whose record has no headline: tdcr-bench's report is a list of timing records
NO_HEADLINE = {"bench_paper", "bench_rao", "bench_rao_reference"}


@pytest.mark.parametrize("stage", sorted(set(stages()) - NO_HEADLINE))
def test_metrics_are_one_headline_file_beside_the_stage_record(stage: str) -> None:
    """``dvc metrics show`` reads a dozen numbers per stage; the detailed records (IDs,
    hashes, tables) are plain outputs."""
    metrics = _paths(stages()[stage].get("metrics"))
    assert len(metrics) == 1, f"{stage}: one metrics file, the headline; got {metrics}"
    outs = _paths(stages()[stage]["outs"])
    assert [o for o in outs if headline_path(o) == Path(metrics[0])], (
        f"{stage}: {metrics[0]} is the headline of no record the stage writes ({outs})"
    )
    assert "plots" not in stages()[stage], f"{stage}: plots are defined at the top level"


@pytest.mark.parametrize("plot", sorted(plots()))
def test_every_plot_names_x_y_axis_titles_and_a_title(plot: str) -> None:
    props = plots()[plot]
    assert {"title", "x", "y", "x_label", "y_label"} <= set(props), plot
    written = {o for s in stages().values() for o in _paths(s["outs"])}
    assert set(props["y"]) <= written, f"{plot}: plots a file no stage writes"
    template = props.get("template")
    if template is not None:
        text = (REPO_ROOT / ".dvc" / "plots" / f"{template}.json").read_text()
        for column in TEMPLATE_COLUMNS[template]:
            assert f'"{column}"' in text or f"datum.{column}" in text, (template, column)


def test_the_plots_of_dvc_yaml_read_only_columns_the_writers_write() -> None:
    """The writers' columns are checked where the files are written (the sweep's NLL table,
    the evaluation's plots); here: every plotted file is one of those."""
    assert set(needed_columns()) == {
        "reports/plots/nll_vs_k/n_components.csv",
        "reports/plots/eval_reliability.csv",
        "reports/plots/eval_reliability_all.csv",
        "reports/plots/eval_per_k.csv",
        "reports/plots/nll_vs_k/paper.csv",
        "reports/plots/paper_eval_reliability_all.csv",
        "reports/rao_2seg/plots/nll_vs_k/n_components.csv",
        "reports/rao_2seg/plots/eval_reliability_all.csv",
    }


@pytest.mark.parametrize(
    ("study", "stage"), [(f, stage) for f in STUDIES for stage in sorted(pipeline(f))]
)
def test_the_studies_run_in_the_repository_root_and_apart_from_make_run(
    study: str, stage: str
) -> None:
    """Its paths are the repository's, none of them an output of the root pipeline or of
    another study, and it logs to MLflow apart (<project>/*), never registering over
    tdcr-mdn."""
    props = pipeline(study)[stage]
    project = STUDIES[study]
    assert props.get("wdir") == "../..", f"{stage}: wdir ../.. (the repository's root)"
    others = [f for f in PIPELINES if f != study]
    taken = {o for f in others for s in pipeline(f).values() for o in _paths(s["outs"])}
    for out in _paths(props["outs"]) + _paths(props.get("metrics")):
        clash = [o for o in taken if out == o or out.startswith(o.rstrip("/") + "/")]
        assert not clash, f"{stage}: {out} is (inside) an output of another pipeline: {clash}"
    assert f"tracking.project={project}" in props["cmd"], stage
    if "tdcr-train" in props["cmd"]:
        cfg = composed(stage)
        assert not cfg.registry.enabled or cfg.registry.name == project, stage


def test_make_run_reproduces_the_root_pipeline_only() -> None:
    """`dvc repro` without a target would read dvc.yaml alone (its --help: "'dvc.yaml' by
    default"); the Makefile names it anyway, and `make paper` names the study."""
    makefile = (REPO_ROOT / "Makefile").read_text()
    assert re.search(r"^run:.*\n\t\$\(VENV\)/bin/dvc repro dvc\.yaml$", makefile, re.M)
    for study in STUDIES:
        assert f"dvc repro {study}" in makefile


def test_the_caches_beside_the_sources_are_not_part_of_a_folder_dep() -> None:
    """A folder dep is hashed file by file; numba compiles new specialisations into
    ``__pycache__`` while later stages run, which would make the stages that list the folder
    look changed and a second `make run` re-run them. DVC's own ignore filter (.dvcignore)
    must leave out the caches of every folder a stage lists, and only them."""
    from dvc.repo import Repo

    ignore = Repo(str(REPO_ROOT)).dvcignore
    folders = {
        REPO_ROOT / dep
        for spec in stages().values()
        for dep in spec.get("deps", [])
        if (REPO_ROOT / dep).is_dir()
    }
    assert folders, "no stage lists a folder dep: the check has nothing to test"
    for folder in sorted(folders):
        cache = folder / "__pycache__"
        for name in ("module.cpython-311.pyc", "kernels._solve-10.py311.nbi", "k.py311.1.nbc"):
            assert ignore.is_ignored_file(str(cache / name)), f"{cache / name} is hashed"
        for source in folder.glob("*.py"):
            assert not ignore.is_ignored_file(str(source)), f"{source} is ignored by DVC"
