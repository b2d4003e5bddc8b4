"""Append-only events, one-transaction writes and the content-addressed store."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from sqlalchemy import select, text
from sqlalchemy.exc import DBAPIError, IntegrityError

from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Batch, Event, Measurement
from pmt_lab.db.repository import Actor, create_batch, record_event, store_file
from pmt_lab.db.store import FileStore, sha256_bytes
from pmt_lab.errors import WorkFailedError

ACTOR = Actor("ada", "bench-1")


def _open(url: str):
    return open_database(load_settings(overrides={"database.url": url}).settings)


def test_events_cannot_be_changed_or_deleted(db_url: str) -> None:
    db = _open(db_url)
    with db.write() as session:
        record_event(session, ACTOR, "lamp.on", {"irradiance": 20.0})
    for statement in ("UPDATE event SET kind = 'forged'", "DELETE FROM event"):
        with pytest.raises(DBAPIError, match="append-only"), db.write() as session:
            session.execute(text(statement))
    with db.read() as session:
        (event,) = session.scalars(select(Event)).all()
        assert (event.kind, event.operator, event.station) == ("lamp.on", "ada", "bench-1")
        assert event.time.tzinfo is not None
    db.dispose()


def test_a_failing_write_leaves_nothing(db_url: str) -> None:
    db = _open(db_url)
    with pytest.raises(RuntimeError), db.write() as session:
        create_batch(session, ACTOR, "B1")
        raise RuntimeError("power cut")
    with db.read() as session:
        assert session.scalars(select(Batch)).all() == []
        assert session.scalars(select(Event)).all() == []
    db.dispose()


def test_foreign_keys_and_checks_are_enforced(db_url: str) -> None:
    db = _open(db_url)
    with pytest.raises(IntegrityError), db.write() as session:
        session.add(
            Measurement(
                sample_id=999,
                step=1,
                quantity="length",
                region="irr",
                value=1.0,
                unit="mm",
                operator="a",
                station="s",
            )
        )
    with pytest.raises(IntegrityError), db.write() as session:
        session.add(
            Measurement(
                step=1,
                quantity="length",
                region="irr",
                value=1.0,
                unit="mm",
                operator="a",
                station="s",
            )
        )  # neither sample nor batch
    db.dispose()


def test_stored_files_are_indexed_once(db_url: str) -> None:
    db = _open(db_url)
    with db.write() as session:
        a = store_file(session, db.store, b"P4\n1 1\n\x80", "bitmap", "x.pbm")
        b = store_file(session, db.store, b"P4\n1 1\n\x80", "bitmap", "again.pbm")
    assert a == b == sha256_bytes(b"P4\n1 1\n\x80")
    assert db.store.read_bytes(a) == b"P4\n1 1\n\x80"
    db.dispose()


def test_store_sits_beside_a_sqlite_file(tmp_path: Path) -> None:
    db = _open(f"sqlite:///{tmp_path / 'lab' / 'st.sqlite'}")
    assert db.store.root == tmp_path / "lab" / "files"
    db.dispose()


@given(st.binary(max_size=4096))
def test_store_round_trips_any_content(data: bytes) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        store = FileStore(Path(tmp))
        digest = store.put_bytes(data)
        assert store.put_bytes(data) == digest
        assert store.read_bytes(digest) == data
        assert [p.name for p in store.path(digest).parent.iterdir()] == [digest]  # no temp left


def test_store_detects_corruption_and_missing_files(tmp_path: Path) -> None:
    store = FileStore(tmp_path)
    digest = store.put_bytes(b"scan")
    store.path(digest).write_bytes(b"scam")
    with pytest.raises(WorkFailedError, match="corrupt"):
        store.read_bytes(digest)
    with pytest.raises(WorkFailedError, match="missing"):
        store.read_bytes("0" * 64)
    with pytest.raises(ValueError, match="not a sha256"):
        store.path("../../etc/passwd")


def test_database_password_never_reaches_output_or_logs(
    db_url: str, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    import logging
    import os

    from pmt_lab.cli import main

    password = os.environ.get("PMT_LAB_DATABASE__PASSWORD")
    with caplog.at_level(logging.DEBUG):
        for argv in (
            ["batches", "create", "B"],
            ["batches", "list"],
            ["db", "status"],
            ["db", "upgrade"],
            ["status"],
            ["config", "show"],
        ):
            assert main(["-vv", *argv, "--db", db_url]) == 0
        # A failing connection's message must not carry it either.
        bad = db_url.replace("/t_", "/missing_") if "postgresql" in db_url else db_url
        main(["-vv", "batches", "list", "--db", bad])
    out = capsys.readouterr()
    if password is None:
        assert "sqlite" in db_url
        return
    everything = out.out + out.err + caplog.text
    assert "registered batch B" in out.out
    assert password not in everything
