"""Artifact locations of an SQLite store that follow the store when it is copied or moved.

MLflow writes every artifact location as an absolute path (it resolves a relative one
against the working directory): the experiment's ``artifact_location``, every run's
``artifact_uri``, every logged model's and model version's location. A project folder
copied elsewhere (its ``mlflow.db`` and ``mlartifacts/`` together) would therefore keep
reading, and writing, the artifacts of the original folder.

So every experiment of an SQLite store carries the tag ``tdcr.store_db``: the store file it
was last used from. When a stage opens the store (:func:`follow_store`, called by
``tracking.runs.open_store`` under the store's lock) and the store file is not that one, the
store was copied or moved: every location under the old store's folder is re-pointed to the
same place under the new store's folder (``<old folder>/mlartifacts/...`` becomes
``<new folder>/mlartifacts/...``), in one transaction, and the tag is updated. A location
outside the store's folder (an artifact folder given by absolute path, a server's
``mlflow-artifacts:``, ``s3://``) is left as it is: it does not travel with the store.

Start ``mlflow ui`` on a copied store after a stage (or :func:`follow_store`) has opened it.
"""

from __future__ import annotations

import contextlib
import logging
import sqlite3
import urllib.parse
from pathlib import Path
from typing import Any

from mlflow.entities import ViewType

from tdcr_mdn.tracking import tags as T

log = logging.getLogger(__name__)

__all__ = ["follow_store", "local_location", "mark_experiment", "sqlite_file"]

TEXT_TYPES = ("CHAR", "TEXT", "CLOB", "STRING")


def sqlite_file(uri: str) -> Path | None:
    """The store file of an ``sqlite:///`` URI (resolved), None for other stores."""
    if not uri.startswith("sqlite:///"):
        return None
    return Path(uri.removeprefix("sqlite:///").split("?", 1)[0]).resolve()


def local_location(location: str | None) -> Path | None:
    """The folder of a local artifact location (``file:///...`` or an absolute path)."""
    if not location:
        return None
    parts = urllib.parse.urlparse(location)
    if parts.scheme == "file":
        return Path(urllib.parse.unquote(parts.path))
    if parts.scheme == "" and Path(location).is_absolute():
        return Path(location)
    return None


def _as_location(folder: Path, like: str) -> str:
    """``folder`` written the way ``like`` is (a ``file://`` URI or a plain path)."""
    return folder.as_uri() if like.startswith("file:") else str(folder)


def mark_experiment(client: Any, experiment_id: str, db: Path) -> None:
    """Tag the experiment with the store file it is used from (``tdcr.store_db``)."""
    client.set_experiment_tag(experiment_id, T.STORE_DB, str(db))


def follow_store(client: Any, db: Path) -> list[tuple[str, str]]:
    """Re-point the locations of a store copied or moved to ``db`` (see the module
    docstring) and mark every experiment with ``db``; return the ``(old, new)`` location
    prefixes re-pointed.

    An experiment without the tag (made before this rule, or by MLflow itself) is marked
    when its location lies in ``db``'s folder, and left unmarked otherwise (its store file
    is not known, so it is never re-pointed).
    """
    moved: dict[str, str] = {}
    for exp in client.search_experiments(view_type=ViewType.ALL):
        folder = local_location(exp.artifact_location)
        recorded = exp.tags.get(T.STORE_DB)
        if recorded == str(db):
            continue
        if recorded is None:
            if folder is not None and folder.is_relative_to(db.parent):
                mark_experiment(client, exp.experiment_id, db)
            continue
        old_root = Path(recorded).parent
        if folder is not None and folder.is_relative_to(old_root):
            new = db.parent / folder.relative_to(old_root)
            moved[exp.artifact_location] = _as_location(new, exp.artifact_location)
    if moved:
        _rewrite(db, moved)
        for old, new in moved.items():
            log.warning(
                "the MLflow store %s was copied or moved: its artifact locations under %s "
                "now point to %s",
                db,
                old,
                new,
            )
            if not local_location(new).is_dir():  # type: ignore[union-attr]
                log.warning("%s does not exist: copy the artifacts with the store", new)
    for exp in client.search_experiments(view_type=ViewType.ALL):
        if exp.tags.get(T.STORE_DB) not in (None, str(db)):
            mark_experiment(client, exp.experiment_id, db)
    return sorted(moved.items())


def _rewrite(db: Path, moved: dict[str, str]) -> None:
    """Replace each old location prefix by its new one in every text column of the store
    (experiments, runs, logged models, model versions, traces), in one transaction."""
    with contextlib.closing(sqlite3.connect(db, timeout=60)) as con, con:
        tables = [
            row[0]
            for row in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
            if not row[0].startswith(("sqlite_", "alembic"))
        ]
        for table in tables:
            columns = [
                row[1]
                for row in con.execute(f'PRAGMA table_info("{table}")')
                if any(t in str(row[2]).upper() for t in TEXT_TYPES)
            ]
            for column in columns:
                for old, new in moved.items():
                    con.execute(
                        f'UPDATE "{table}" SET "{column}" = ? || substr("{column}", ?) '
                        f'WHERE "{column}" = ? OR substr("{column}", 1, ?) = ?',
                        (new, len(old) + 1, old, len(old) + 1, old + "/"),
                    )
