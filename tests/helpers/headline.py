"""The check every stage's headline metrics file passes (``tdcr_mdn.headline``)."""

from __future__ import annotations

import json
from pathlib import Path

from tdcr_mdn.headline import MAX_KEYS, headline_path


def check_headline(record: Path, *, at_least: int = 3) -> dict[str, float]:
    """The headline beside ``record``: flat, numbers only, a few keys; returned."""
    path = headline_path(record)
    assert path.is_file(), f"no headline metrics file {path} beside {record}"
    headline = json.loads(path.read_text())
    assert isinstance(headline, dict) and at_least <= len(headline) <= MAX_KEYS, headline
    for key, value in headline.items():
        assert isinstance(value, int | float) and not isinstance(value, bool), (key, value)
    return headline
