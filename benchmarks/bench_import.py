"""A 600 k-row measurements import next to a writer, as a dry run writes (SQLite).

Figures: the import's wall time and peak memory (its own process), and the longest
time one small write transaction of the concurrent writer waited (the write lock held
by the import). Before the staging import (#23): 71.5 s holding the lock, 1.6 GB for
300 k rows, the writer dead at the 30 s busy timeout.

Run with ``.venv/bin/python benchmarks/run.py import``; ``PMT_BENCH_IMPORT_ROWS`` sets
the size (default 600 000).
"""

from __future__ import annotations

import datetime as dt
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pmt_lab.config import load_settings
from pmt_lab.db import database, open_database
from pmt_lab.db.repository import Actor, create_batch, create_samples, record_event

ACTOR = Actor("bench", "bench")

#: The import, run in its own process so that its peak memory is its own.
IMPORTER = """
import resource, sys, time
from pathlib import Path
from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.csv_import import import_measurements
from pmt_lab.db.repository import Actor
db = open_database(load_settings(overrides={"database.url": sys.argv[1]}).settings)
start = time.perf_counter()
result = import_measurements(db, Path(sys.argv[2]), Actor("bench", "bench"), "IMPORTED")
seconds = time.perf_counter() - start
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(result.rows, seconds, peak)
"""


def write_file(path: Path, rows: int, samples: int) -> None:
    """A valid measurements CSV, one reading per second (no two the same reading)."""
    start = dt.datetime(2026, 3, 1, tzinfo=dt.UTC)
    with path.open("w", encoding="utf-8") as out:
        out.write("sample,step,region,quantity,value,unit,time\n")
        for k in range(rows):
            when = (start + dt.timedelta(seconds=k)).isoformat()
            region = "irr" if k % 2 else "non"
            out.write(f"P-{k % samples:04d},1,{region},length,{20 + k % 97 * 0.01:.2f},mm,{when}\n")


def main() -> list[tuple[str, float, str]]:
    """Return (what, value, unit) rows."""
    n = int(os.environ.get("PMT_BENCH_IMPORT_ROWS", "600000"))
    # the writer waits as long as it takes, so that the figure is the longest wait (the
    # station's own busy timeout is 30 s)
    database.SQLITE_BUSY_TIMEOUT_MS = 600_000
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.sqlite'}"
        db = open_database(load_settings(overrides={"database.url": url}).settings)
        with db.write() as session:
            batch = create_batch(session, ACTOR, "B")
            create_samples(session, ACTOR, batch, ["S"])
            create_batch(session, ACTOR, "IMPORTED")
        csv_path = Path(tmp) / "big.csv"
        write_file(csv_path, n, samples=1000)
        size_mb = csv_path.stat().st_size / 1e6
        proc = subprocess.Popen(
            [sys.executable, "-P", "-c", IMPORTER, url, str(csv_path)],
            stdout=subprocess.PIPE,
            text=True,
        )
        waits: list[float] = []
        while proc.poll() is None:
            start = time.perf_counter()
            with db.write() as session:
                record_event(session, ACTOR, "bench.write", {"n": len(waits)})
            waits.append(time.perf_counter() - start)
            time.sleep(0.05)
        out, _ = proc.communicate()
        db.dispose()
        if proc.returncode != 0:
            raise RuntimeError(f"import failed (exit {proc.returncode})")
        rows, seconds, peak = out.split()
        return [
            ("rows imported", float(rows), "rows"),
            ("file size", size_mb, "MB"),
            ("import wall time", float(seconds), "s"),
            ("import process peak memory (RSS)", float(peak), "MB"),
            ("concurrent writes", float(len(waits)), "transactions"),
            ("longest wait of one concurrent write", max(waits), "s"),
        ]
