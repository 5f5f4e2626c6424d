"""Shared test set-up: quiet, offline trackers and a headless plotting backend."""

from __future__ import annotations

import os

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# A tracking server configured in the shell must not receive test runs.
os.environ.pop("MLFLOW_TRACKING_URI", None)

import tdcr_mdn.cli.schemas  # noqa: F401  (registers the config schemas before any compose)
