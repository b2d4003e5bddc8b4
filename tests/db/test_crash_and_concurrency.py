"""A killed writer leaves no partial record; two writers at once lose nothing.

Both run real separate processes against SQLite and PostgreSQL.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from sqlalchemy import select, text

from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Event, Measurement
from pmt_lab.db.repository import Actor, create_batch, create_samples

WRITER = Path(__file__).with_name("writer_process.py")
ROWS = 20


def _prepared(url: str):
    db = open_database(load_settings(overrides={"database.url": url}).settings)
    with db.write() as session:
        batch = create_batch(session, Actor("setup", "setup"), "B")
        create_samples(session, Actor("setup", "setup"), batch, ["S-1"])
    return db


def _start(url: str, writer: str, transactions: int, *extra: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-P", str(WRITER), url, writer, str(transactions), str(ROWS), *extra],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    assert line == "ready", (line, proc.stderr.read() if proc.stderr else "")
    return proc


def _tags(db) -> Counter[str]:
    with db.read() as session:
        return Counter(session.scalars(select(Measurement.instrument)))


@pytest.mark.slow
def test_writer_killed_mid_transaction_leaves_no_partial_record(db_url: str) -> None:
    db = _prepared(db_url)
    proc = _start(db_url, "w", 6, "--pause-mid", "3")
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write("go\n")
    proc.stdin.flush()
    lines = [proc.stdout.readline().strip() for _ in range(4)]
    assert lines == ["committed 0", "committed 1", "committed 2", "mid 3"]
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    tags = _tags(db)
    assert tags == {f"w-tx{n}": ROWS for n in range(3)}
    with db.read() as session:
        events = session.scalars(select(Event).where(Event.kind == "weighing.recorded")).all()
        assert sorted(e.payload["tag"] for e in events) == [f"w-tx{n}" for n in range(3)]
        assert all(e.operator == "op-w" and e.station == "station-w" for e in events)
        if db.engine.dialect.name == "sqlite":
            assert session.execute(text("PRAGMA integrity_check")).scalar() == "ok"
    # The database is not left locked: another writer completes its work.
    again = _start(db_url, "v", 2)
    out, err = again.communicate("go\n", timeout=60)
    assert again.returncode == 0, err
    assert _tags(db)["v-tx1"] == ROWS
    db.dispose()


@pytest.mark.slow
def test_two_stations_writing_at_once_lose_nothing(db_url: str) -> None:
    db = _prepared(db_url)
    transactions = 15
    writers = [_start(db_url, name, transactions) for name in ("a", "b")]
    for proc in writers:  # both are connected and waiting: release them together
        assert proc.stdin is not None
        proc.stdin.write("go\n")
        proc.stdin.flush()
    for proc in writers:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert out.split("\n")[-2] == f"committed {transactions - 1}"
    tags = _tags(db)
    assert tags == {f"{w}-tx{n}": ROWS for w in "ab" for n in range(transactions)}
    with db.read() as session:
        stations = Counter(
            session.scalars(select(Measurement.station).where(Measurement.instrument.like("%-tx%")))
        )
        assert stations == {"station-a": ROWS * transactions, "station-b": ROWS * transactions}
    db.dispose()
