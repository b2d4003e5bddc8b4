"""Schema migrations (Alembic) and the one way the station opens its database.

:func:`open_database` upgrades the schema to the newest revision on start; a SQLite file
that already holds data is first copied with SQLite's online backup API into
``<data dir>/backups/``, so a failed migration never costs a record.
"""

from __future__ import annotations

import datetime as dt
import logging
import sqlite3
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, String, inspect
from sqlalchemy.engine import URL
from sqlalchemy.exc import OperationalError, SQLAlchemyError

from pmt_lab.config import Settings
from pmt_lab.db.database import Database, create_db_engine, redacted, store_dir_for
from pmt_lab.db.store import FileStore
from pmt_lab.errors import WorkFailedError

logger = logging.getLogger(__name__)

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"


def _config() -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    return cfg


def head_revision() -> str:
    """Return the newest schema revision this program knows."""
    head = ScriptDirectory.from_config(_config()).get_current_head()
    assert head is not None
    return head


def current_revision(engine: Engine) -> str | None:
    """Return the database's schema revision, or ``None`` for an empty database."""
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Migrate the schema up (or down, for a lower ``revision``) in one transaction."""
    cfg = _config()
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        target = head_revision() if revision == "head" else revision
        current = MigrationContext.configure(conn).get_current_revision()
        script = ScriptDirectory.from_config(cfg)
        is_down = (
            current is not None
            and target != current
            and (
                target == "base"
                or target in {r.revision for r in script.iterate_revisions(current, "base")}
            )
        )
        if is_down:
            command.downgrade(cfg, target)
        else:
            command.upgrade(cfg, target)


def backup_sqlite(url: URL, keep: int, label: str) -> Path | None:
    """Copy a SQLite database file into ``backups/`` beside it; keep the newest ``keep``.

    Uses SQLite's online backup API, so a concurrent writer cannot tear the copy.

    Returns the backup's path, or ``None`` when there is no file to back up.
    """
    if url.get_backend_name() != "sqlite" or not url.database or url.database == ":memory:":
        return None
    source = Path(url.database).expanduser()
    if not source.is_file() or source.stat().st_size == 0:
        return None
    backup_dir = source.parent / "backups"
    backup_dir.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S%fZ")
    target = backup_dir / f"{source.stem}-{stamp}-{label}.sqlite"
    with sqlite3.connect(source) as src, sqlite3.connect(target) as dst:
        src.backup(dst)
    src.close()
    dst.close()
    backups = sorted(backup_dir.glob(f"{source.stem}-*.sqlite"))
    for old in backups[:-keep]:
        old.unlink()
    logger.info("backed up %s to %s before migrating", source, target)
    return target


def open_database(settings: Settings, *, migrate: bool = True) -> Database:
    """Open the configured database, upgrading its schema first when ``migrate`` is set.

    Raises
    ------
    WorkFailedError
        The database cannot be reached, or its schema is newer than this program.
    """
    url = settings.database_url()
    engine = create_db_engine(url)
    try:
        current = current_revision(engine)
        head = head_revision()
        if migrate and current != head:
            known = {r.revision for r in ScriptDirectory.from_config(_config()).walk_revisions()}
            if current is not None and current not in known:
                raise WorkFailedError(
                    f"database {redacted(url)} has schema revision {current}, newer than this "
                    f"pmt-lab knows ({head}); upgrade pmt-lab"
                )
            if current is not None or inspect(engine).get_table_names():
                backup_sqlite(url, settings.database.backup_keep, f"rev-{current or 'none'}")
            logger.info("migrating %s from %s to %s", redacted(url), current, head)
            upgrade(engine)
    except OperationalError as exc:
        engine.dispose()
        reason = str(exc.orig).strip() if exc.orig is not None else str(exc)
        raise WorkFailedError(f"cannot open database {redacted(url)}: {reason}") from None
    except SQLAlchemyError:
        engine.dispose()
        raise
    store = FileStore(store_dir_for(url, settings.database.data_dir))
    return Database(engine, store, settings.station.name, settings.station.operator)


def compare_type(
    context: Any, _inspected: Any, _column: Any, inspected_type: Any, metadata_type: Any
) -> bool | None:
    """Alembic's type comparison, except that on SQLite VARCHAR(n) and TEXT are one type
    (TEXT affinity, no length enforced), so no difference: migration 0004 widens
    columns on PostgreSQL only. None: Alembic's own comparison decides."""
    if (
        context.dialect.name == "sqlite"
        and isinstance(inspected_type, String)
        and isinstance(metadata_type, String)
    ):
        return False
    return None
