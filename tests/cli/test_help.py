"""Every console script's --help: the app's name and usage, and only its own config groups;
tab completion (``-sc install=bash``)."""

from __future__ import annotations

import importlib
import string
import tomllib

import pytest
from omegaconf import OmegaConf

from tests.helpers.configs import compose_config
from tests.helpers.paths import REPO_ROOT

# the config groups each app composes (an independent list: the help generates its own)
GROUPS = {
    "tdcr-train": {"ablation", "callbacks", "data", "datamodule", "experiment", "hparams_search",
                   "logger", "model", "paths", "sweep", "tracking", "trainer"},
    "tdcr-evaluate": {"data", "paths", "robot", "tracking"},
    "tdcr-plan": {"env", "lab", "paths", "planner", "robot", "tracking", "uncertainty"},
    "tdcr-plan-study": {"paths", "tracking"},
    "tdcr-risk": {"env@envs.cavity", "env@envs.collapse", "env@envs.effusion",
                  "env@envs.obstacle", "lab", "paths", "robot", "tracking", "uncertainty"},
    "tdcr-train-risk": {"data", "paths", "robot", "tracking"},
    "tdcr-bench": {"bench", "lab", "paths", "robot", "sensor", "tracking", "uncertainty"},
    "tdcr-demo": {"paths", "robot"},
    "tdcr-simulate": {"data", "lab", "paths", "robot", "sensor", "tracking", "uncertainty"},
    "tdcr-import": {"lab", "paths", "robot", "sensor"},
}  # fmt: skip
ALL_GROUPS = set().union(*GROUPS.values())


def console_scripts() -> dict[str, str]:
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    return dict(project["scripts"])


def run_script(script: str, monkeypatch: pytest.MonkeyPatch, capsys, *args: str) -> str:
    """What ``<script> <args>`` prints (the console script's entry point, in this process)."""
    module, function = console_scripts()[script].split(":")
    monkeypatch.setattr("sys.argv", [script, *args])
    try:
        getattr(importlib.import_module(module), function)()
    except SystemExit as done:  # Hydra exits after --help
        assert done.code in (0, None)
    return capsys.readouterr().out


def rendered_help(script: str, *overrides: str) -> str:
    """The app's help template filled in from its composed config, as ``--help`` fills it
    (Hydra's own ``--help`` takes seconds per app: it lists every group of every search path
    whether the template shows them or not)."""
    config_name = console_scripts()[script].split(":")[0].rsplit(".", 1)[-1]
    config_name = {"import_captures": "import"}.get(config_name, config_name)
    cfg = compose_config(config_name, *overrides, hydra=True)
    template = string.Template(OmegaConf.select(cfg, "hydra.help.template"))
    return template.substitute(
        CONFIG="", FLAGS_HELP="", APP_CONFIG_GROUPS="", HYDRA_CONFIG_GROUPS=""
    )


def listed_groups(text: str) -> set[str]:
    section = text.split("== Config groups ==", 1)[1].split("== Config ==", 1)[0]
    return {line.split(":")[0] for line in section.splitlines() if ": " in line}


def test_every_console_script_has_its_groups_listed_here() -> None:
    assert sorted(GROUPS) == sorted(console_scripts())


def check_help(script: str, text: str) -> None:
    assert text.startswith(f"{script}: ") and f"Usage: {script} " in text
    assert "powered by Hydra" not in text
    assert listed_groups(text) == GROUPS[script]
    assert not listed_groups(text) & (ALL_GROUPS - GROUPS[script])  # no other app's group
    assert f"{script} --hydra-help" in text and f"{script} -sc install=bash" in text


@pytest.mark.parametrize("script", sorted(GROUPS))
def test_help_names_the_app_its_usage_and_only_its_groups(script: str) -> None:
    check_help(script, rendered_help(script))


@pytest.mark.slow  # about 5 s per app (Hydra lists every config group before printing)
@pytest.mark.parametrize("script", sorted(GROUPS))
def test_console_script_help(script: str, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    check_help(script, run_script(script, monkeypatch, capsys, "--help"))


def test_tdcr_train_help_marks_the_current_choice_and_lists_the_options(
    monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    text = run_script("tdcr-train", monkeypatch, capsys, "--help", "data=nano")
    check_help("tdcr-train", text)
    assert "\ndata: default, dense, nano*, paper, sparse\n" in text
    assert "\nsweep: collapse_ablation, history, n_components  (none chosen)\n" in text
    assert (
        "\nablation: baseline, high_lr, no_early_stopping, no_normalisation, weight_decay" in text
    )
    assert "\nhparams_search: mdn_optuna  (none chosen)\n" in text
    assert not {"planner", "bench", "env"} & listed_groups(text)


def test_tab_completion_script(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    text = run_script("tdcr-train", monkeypatch, capsys, "-sc", "install=bash")
    assert "hydra_bash_completion()" in text
    assert text.rstrip().endswith(
        "complete -o nospace -o default -F hydra_bash_completion tdcr-train"
    )
