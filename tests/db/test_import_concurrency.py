"""A large measurements import does not starve another writer (SQLite's one write lock).

A 600 k-row import once held the lock for 71.5 s, past the 30 s busy timeout, and a dry
run writing at the same time died with ``database is locked``. Here a smaller file is
imported by a separate process while this process writes like a dry run (an event and a
reading per transaction) with a busy timeout of 2 s: every write must get through, and
the import must arrive whole. The 600 k-row figures are in ``benchmarks/bench_import.py``.
"""

from __future__ import annotations

import datetime as dt
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select

from pmt_lab.config import load_settings
from pmt_lab.db import database, open_database
from pmt_lab.db.models import Measurement
from pmt_lab.db.repository import Actor, create_batch, create_samples, find_sample, record_event

ROWS = 30_000
BUSY_MS = 2000


def write_file(path: Path, rows: int, samples: int = 200) -> None:
    """A valid measurements CSV of ``rows`` rows over ``samples`` samples (one second
    apart, so that no two are the same reading)."""
    start = dt.datetime(2026, 3, 1, tzinfo=dt.UTC)
    with path.open("w", encoding="utf-8") as out:
        out.write("sample,step,region,quantity,value,unit,time\n")
        for k in range(rows):
            when = (start + dt.timedelta(seconds=k)).isoformat()
            region = "irr" if k % 2 else "non"
            out.write(f"P-{k % samples:04d},1,{region},length,{20 + k % 97 * 0.01:.2f},mm,{when}\n")


@pytest.mark.slow
def test_a_writer_with_a_short_busy_timeout_gets_through_a_large_import(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    url = f"sqlite:///{tmp_path / 'st.sqlite'}"
    monkeypatch.setattr(database, "SQLITE_BUSY_TIMEOUT_MS", BUSY_MS)
    db = open_database(load_settings(overrides={"database.url": url}).settings)
    actor = Actor("dry-run", "sim")
    with db.write() as session:
        batch = create_batch(session, actor, "B")
        create_samples(session, actor, batch, ["S-1"])
        create_batch(session, actor, "IMPORTED")
    csv_path = tmp_path / "big.csv"
    write_file(csv_path, ROWS)
    importer = subprocess.Popen(
        [
            sys.executable,
            "-P",
            "-m",
            "pmt_lab",
            "measurements",
            "import",
            str(csv_path),
            "--db",
            url,
            "--create-in",
            "IMPORTED",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )
    writes = 0
    longest = 0.0
    try:
        while importer.poll() is None:
            start = time.perf_counter()
            with db.write() as session:
                sample = find_sample(session, "S-1")
                assert sample is not None
                session.add(
                    Measurement(
                        sample_id=sample.id,
                        step=2,
                        quantity="mass",
                        region="non",
                        value=1.0 + writes,
                        unit="g",
                        instrument="sim-balance",
                        operator=actor.operator,
                        station=actor.station,
                        source="run",
                    )
                )
                record_event(session, actor, "weighing.recorded", {"n": writes})
            longest = max(longest, time.perf_counter() - start)
            writes += 1
            time.sleep(0.02)  # a weighing every few tens of ms, as a fast dry run
        out, err = importer.communicate(timeout=60)
    finally:
        if importer.poll() is None:
            importer.kill()
    assert importer.returncode == 0, err
    assert f"imported {ROWS} measurement(s)" in out
    assert writes > 0 and longest < BUSY_MS / 1000
    with db.read() as session:
        sources = session.scalars(
            select(func.count()).select_from(Measurement).where(Measurement.source != "run")
        )
        assert sources.one() == ROWS
    db.dispose()
