"""Schema migrations on both engines: from empty, between revisions, and on start."""

from __future__ import annotations

import datetime as dt
import sqlite3
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect, text

from pmt_lab.config import load_settings
from pmt_lab.db import create_db_engine, open_database, upgrade
from pmt_lab.db.migrate import compare_type, current_revision, head_revision
from pmt_lab.db.models import Base
from pmt_lab.errors import WorkFailedError


def _engine(url: str):
    """An engine for ``url`` with the password from the environment, as the station does."""
    return create_db_engine(load_settings(overrides={"database.url": url}).settings.database_url())


TABLES = {
    "model_calibration",
    "batch",
    "sample",
    "design",
    "run",
    "event",
    "measurement",
    "stored_file",
    "scan",
    "evaluation",
    "import_row",
    "alembic_version",
}


def test_upgrade_from_empty_matches_the_models(db_url: str) -> None:
    engine = _engine(db_url)
    assert current_revision(engine) is None
    upgrade(engine)
    assert current_revision(engine) == head_revision() == "0005"
    assert set(inspect(engine).get_table_names()) == TABLES
    with engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": compare_type})
        diff = compare_metadata(context, Base.metadata)
    assert diff == []
    engine.dispose()


def test_upgrade_between_revisions_keeps_data_and_downgrades(db_url: str) -> None:
    engine = _engine(db_url)
    upgrade(engine, "0001")
    now = dt.datetime.now(dt.UTC)
    with engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO batch (label, formulation, notes, operator, station, created_at) "
                "VALUES ('B7', 'EA/tBA', '', 'ada', 'bench', :t)"
            ),
            {"t": now},
        )
        conn.execute(
            text(
                "INSERT INTO event (time, kind, payload, operator, station) "
                "VALUES (:t, 'k', '{}', 'ada', 'bench')"
            ),
            {"t": now},
        )
        # Before 0002, events could still be changed.
        conn.execute(text("UPDATE event SET kind = 'k2'"))
    upgrade(engine, "0002")
    with engine.begin() as conn:
        assert conn.execute(text("SELECT label FROM batch")).scalar_one() == "B7"
        assert conn.execute(text("SELECT kind FROM event")).scalar_one() == "k2"
    upgrade(engine, "0001")
    assert current_revision(engine) == "0001"
    with engine.begin() as conn:
        conn.execute(text("UPDATE event SET kind = 'k3'"))  # trigger gone again
    upgrade(engine, "base")
    assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
    upgrade(engine)
    assert current_revision(engine) == "0005"
    engine.dispose()


def test_open_database_backs_up_sqlite_before_migrating(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'st.sqlite'}"
    engine = create_db_engine(url)
    upgrade(engine, "0001")
    with engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO batch (label, formulation, notes, operator, station, created_at) "
                "VALUES ('B1', '', '', 'ada', 'bench', '2026-01-01 00:00:00')"
            )
        )
    engine.dispose()
    db = open_database(load_settings(overrides={"database.url": url}).settings)
    assert current_revision(db.engine) == "0005"
    (backup,) = (tmp_path / "backups").glob("st-*-rev-0001.sqlite")
    with sqlite3.connect(backup) as raw:
        assert raw.execute("SELECT label FROM batch").fetchall() == [("B1",)]
        assert raw.execute("SELECT version_num FROM alembic_version").fetchall() == [("0001",)]
    raw.close()
    # Up to date: no further backup on the next start.
    db.dispose()
    open_database(load_settings(overrides={"database.url": url}).settings).dispose()
    assert len(list((tmp_path / "backups").glob("*.sqlite"))) == 1


def test_fresh_sqlite_gets_wal_and_foreign_keys(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'new' / 'st.sqlite'}"
    db = open_database(load_settings(overrides={"database.url": url}).settings)
    with db.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    assert not (tmp_path / "new" / "backups").exists()  # nothing to back up
    db.dispose()


def test_schema_newer_than_the_program_is_refused(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'st.sqlite'}"
    engine = create_db_engine(url)
    upgrade(engine)
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = '9999'"))
    engine.dispose()
    with pytest.raises(WorkFailedError, match="newer than this pmt-lab"):
        open_database(load_settings(overrides={"database.url": url}).settings)


def test_unreachable_database_is_a_clear_failure(tmp_path: Path) -> None:
    url = "postgresql+psycopg://pmt@127.0.0.1:1/nowhere"
    with pytest.raises(WorkFailedError, match="cannot open database postgresql"):
        open_database(load_settings(overrides={"database.url": url}).settings)


def test_0004_fits_what_is_written(db_url: str) -> None:
    """An import's source (``csv:`` + 64 hex digits) and long file names fit after 0004;
    before it PostgreSQL refused them (VARCHAR(32)), SQLite never noticed."""
    engine = _engine(db_url)
    upgrade(engine, "0003")
    now = dt.datetime.now(dt.UTC)
    row = {
        "t": now,
        "sha": "ab" * 32,
        "source": "csv:" + "ab" * 32,
        "name": "n" * 300,
        "target": "t" * 200,
    }
    insert_file = text(
        "INSERT INTO stored_file (sha256, kind, size, original_name, created_at) "
        "VALUES (:sha, 'measurements-csv', 1, :name, :t)"
    )
    if engine.dialect.name == "postgresql":
        from sqlalchemy.exc import DataError

        with pytest.raises(DataError), engine.begin() as conn:
            conn.execute(insert_file, row)
    upgrade(engine)
    with engine.begin() as conn:
        conn.execute(insert_file, row)
        conn.execute(
            text(
                "INSERT INTO batch (label, formulation, notes, operator, station, created_at) "
                "VALUES ('B1', '', '', 'ada', 'bench', :t)"
            ),
            row,
        )
        conn.execute(
            text(
                "INSERT INTO measurement (batch_id, step, quantity, value, unit, instrument, "
                "operator, station, time, recorded_at, source, note) VALUES ((SELECT id FROM "
                "batch), 1, 'thickness', 0.3, 'mm', :name, 'ada', 'bench', :t, :t, :source, '')"
            ),
            row,
        )
        conn.execute(
            text(
                "INSERT INTO design (target, parameters, shrink_ratios, printer_profile, files, "
                "operator, station, created_at) VALUES (:target, '{}', '{}', 'p', '{}', 'ada', "
                "'bench', :t)"
            ),
            row,
        )
        assert conn.execute(text("SELECT source FROM measurement")).scalar_one() == row["source"]
    engine.dispose()
