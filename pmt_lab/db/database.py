"""Opening the sample database: engine, pragmas, transactions, the file store beside it.

Nothing here runs at import time; :func:`open_database` builds the engine from a URL.
Every write goes through :meth:`Database.write`, one transaction that commits whole or
not at all. On SQLite the file runs in WAL mode with foreign keys on, and write
transactions start with ``BEGIN IMMEDIATE`` so two writers queue on the lock (for up to
``busy_timeout``) instead of failing half-way when a read lock cannot be upgraded.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.orm import Session, sessionmaker

from pmt_lab.db.store import FileStore
from pmt_lab.folders import make_dirs

logger = logging.getLogger(__name__)

#: How long (ms) a SQLite writer waits for another station's transaction to finish.
SQLITE_BUSY_TIMEOUT_MS = 30_000


def redacted(url: URL | str) -> str:
    """Render a database URL for people and logs, never with its password."""
    return make_url(url).render_as_string(hide_password=True)


def _install_sqlite_hooks(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Let SQLAlchemy, not the driver, decide when transactions begin.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout = {SQLITE_BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.execute("PRAGMA journal_mode = WAL")
        cursor.execute("PRAGMA synchronous = FULL")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        immediate = conn.get_execution_options().get("sqlite_immediate", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


def create_db_engine(url: URL | str) -> Engine:
    """Create an engine for ``url`` with the station's connection settings.

    Parameters
    ----------
    url
        Any SQLAlchemy URL. A SQLite file's folder is created if missing.
    """
    url = make_url(url)
    if url.get_backend_name() == "sqlite":
        if url.database and url.database != ":memory:":
            make_dirs(Path(url.database).expanduser().parent)
        engine = create_engine(url)
        _install_sqlite_hooks(engine)
        return engine
    return create_engine(url, pool_pre_ping=True)


@dataclass
class Database:
    """An open sample database and the content-addressed file store beside it."""

    engine: Engine
    store: FileStore
    station: str
    operator: str

    def __post_init__(self) -> None:
        writer = self.engine
        if self.engine.dialect.name == "sqlite":
            writer = self.engine.execution_options(sqlite_immediate=True)
        self._read_sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._write_sessions = sessionmaker(writer, expire_on_commit=False)

    @property
    def url(self) -> str:
        """The database URL with the password hidden."""
        return redacted(self.engine.url)

    @contextmanager
    def write(self) -> Iterator[Session]:
        """One write transaction: commits on success, rolls back whole on any error."""
        with self._write_sessions.begin() as session:
            yield session

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A read-only session; anything it flushed is rolled back.

        Objects read stay usable afterwards (detached, attributes as loaded).
        """
        with self._read_sessions() as session:
            try:
                yield session
            finally:
                session.expunge_all()
                session.rollback()

    def dispose(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()


def store_dir_for(url: URL, data_dir: Path) -> Path:
    """Return where the file store lives: beside a SQLite file, else under ``data_dir``."""
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        assert url.database is not None
        return Path(url.database).expanduser().parent / "files"
    return data_dir / "files"
