"""A copy of the repository as a fresh clone would have it, and DVC and git run in it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from tests.helpers.paths import REPO_ROOT

ENV = {**os.environ, "DVC_NO_ANALYTICS": "1", "GIT_AUTHOR_NAME": "t", "GIT_COMMITTER_NAME": "t"}
ENV |= {"GIT_AUTHOR_EMAIL": "t@example.org", "GIT_COMMITTER_EMAIL": "t@example.org"}


def run(cwd: Path, *args: str) -> str:
    out = subprocess.run(args, cwd=cwd, env=ENV, capture_output=True, text=True, check=False)
    assert out.returncode == 0, f"{' '.join(args)} failed:\n{out.stdout}\n{out.stderr}"
    return out.stdout + out.stderr


def dvc(cwd: Path, *args: str) -> str:
    return run(cwd, sys.executable, "-m", "dvc", *args)


def fresh_clone(tmp_path: Path) -> Path:
    """The repository's files as git sees them (committed or not, ignored ones and untracked
    reports left out), committed into a new git repository: a clone without data, models or
    the outputs of a local run."""

    def listed(*flags: str) -> set[str]:
        out = subprocess.run(
            ["git", "ls-files", "-z", *flags], cwd=REPO_ROOT, capture_output=True, check=True
        )
        return {f.decode() for f in out.stdout.split(b"\0") if f}

    # untracked work in progress comes along, but not the untracked outputs a `make run` in
    # this checkout left under reports/ (a clone has only the committed ones)
    others = {f for f in listed("--others", "--exclude-standard") if not f.startswith("reports/")}
    repo = tmp_path / "clone"
    for name in sorted(listed("--cached") | others):
        if (REPO_ROOT / name).is_file():
            (repo / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO_ROOT / name, repo / name)
    run(repo, "git", "init", "-q")
    run(repo, "git", "add", "-A")
    run(repo, "git", "commit", "-qm", "clone")
    return repo
