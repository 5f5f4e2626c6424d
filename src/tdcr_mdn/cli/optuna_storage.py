"""The Optuna study store of ``tdcr-train -m hparams_search=...`` (``hydra.sweeper.storage``).

``conf/hparams_search/mdn_optuna.yaml`` instantiates :func:`rdb_storage` with
``sqlite:///<paths.root_dir>/optuna.db``, so a search that is run again (or was interrupted)
continues its study, which is named after the sweep.

Why a factory and not the URL itself: hydra-optuna-sweeper 1.3 requires optuna < 3, and
optuna 2.10's schema bookkeeping (``_VersionManager``) opens connections it never commits
or closes. Under SQLAlchemy 2 (which MLflow brings) the alembic stamp of a new database is
rolled back and the open connection keeps SQLite locked, so ``create_study`` fails with an
``AssertionError`` or "database is locked" (hydra issue #2562, fixed in optuna 3.1).
:class:`_CommittingVersionManager` does the same bookkeeping in committed, closed
transactions; everything else is optuna's own ``RDBStorage``.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

import alembic.migration
from optuna.storages import RDBStorage
from optuna.storages._rdb import storage as optuna_rdb

log = logging.getLogger(__name__)


class _CommittingVersionManager(optuna_rdb._VersionManager):
    """optuna 2.10's schema version bookkeeping in committed, closed transactions."""

    def _init_alembic(self) -> None:
        logging.getLogger("alembic").setLevel(logging.WARN)
        with self.engine.begin() as connection:
            context = alembic.migration.MigrationContext.configure(connection)
            if context.get_current_revision() is not None:
                return
            revision = (
                self.get_head_version()
                if self._is_alembic_supported()
                else self._get_base_version()
            )
            context.stamp(self._create_alembic_script(), revision)

    def _set_alembic_revision(self, revision: str) -> None:
        with self.engine.begin() as connection:
            context = alembic.migration.MigrationContext.configure(connection)
            context.stamp(self._create_alembic_script(), revision)

    def get_current_version(self) -> str:
        with self.engine.connect() as connection:
            context = alembic.migration.MigrationContext.configure(connection)
            version = context.get_current_revision()
        if version is None:
            raise RuntimeError(f"optuna storage {self.url}: the database has no schema version")
        return version


@contextlib.contextmanager
def _committing_versions() -> Iterator[None]:
    """``RDBStorage`` builds its version manager by the module's name: swap it in the block."""
    original = optuna_rdb._VersionManager
    optuna_rdb._VersionManager = _CommittingVersionManager  # type: ignore[misc]
    try:
        yield
    finally:
        optuna_rdb._VersionManager = original  # type: ignore[misc]


def rdb_storage(url: str) -> RDBStorage:
    """Optuna's database storage at ``url`` (``sqlite:///path/optuna.db``, ``postgresql://``),
    created on first use; a study in it is continued by ``load_if_exists``."""
    if not isinstance(url, str) or "://" not in url:
        raise ValueError(
            f"hydra.sweeper.storage.url={url!r}: allowed is an SQLAlchemy database URL "
            "such as sqlite:///optuna.db"
        )
    with _committing_versions():
        storage = RDBStorage(url)
    log.info("optuna storage %s", url)
    return storage
