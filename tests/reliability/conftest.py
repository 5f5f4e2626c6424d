"""Fixtures of the reliability tests: a small, really full disk (a tmpfs)."""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def _mounted_tmpfs(where: Path, size_bytes: int) -> Iterator[Path]:
    where.mkdir(parents=True, exist_ok=True)
    size_kib = max(4, size_bytes // 1024)
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(where)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip() or 'mount failed'})")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, check=False)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Callable[[int], Path]]:
    """``small_disk(n_bytes)`` mounts a tmpfs of about ``n_bytes`` and returns its folder,
    so that writes there fail with ENOSPC as on a full disk. Skipped with the reason when
    the machine does not allow mounting (not root, or no mount in the container)."""
    if os.geteuid() != 0:
        pytest.skip("a full-disk test needs a tmpfs, and mounting one needs root")
    stack = contextlib.ExitStack()
    count = iter(range(1000))

    def make(n_bytes: int) -> Path:
        return stack.enter_context(_mounted_tmpfs(tmp_path / f"disk{next(count)}", n_bytes))

    with stack:
        yield make
