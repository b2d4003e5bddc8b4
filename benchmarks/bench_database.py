"""Sample-database figures: recorder-style single-row transactions, CSV import, Table 2.

Run with ``.venv/bin/python benchmarks/run.py database``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.csv_import import import_measurements
from pmt_lab.db.models import Measurement
from pmt_lab.db.repository import Actor, create_batch, create_samples, record_event
from pmt_lab.reports.tables import specimen_values, table2

ACTOR = Actor("bench", "bench")


def main() -> list[tuple[str, float, str]]:
    """Return (what, value, unit) rows."""
    rows: list[tuple[str, float, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.sqlite'}"
        db = open_database(load_settings(overrides={"database.url": url}).settings)
        with db.write() as session:
            batch = create_batch(session, ACTOR, "B")
            (sample,) = create_samples(session, ACTOR, batch, ["S"])
            sample_id = sample.id
        n = 300
        start = time.perf_counter()
        for i in range(n):
            with db.write() as session:  # one reading + its event, as the recorder does
                session.add(
                    Measurement(
                        sample_id=sample_id,
                        step=2,
                        quantity="mass",
                        region="non",
                        value=1.0 + i,
                        unit="g",
                        operator="bench",
                        station="bench",
                    )
                )
                record_event(session, ACTOR, "weighing", {"i": i}, sample_id=sample_id)
        elapsed = time.perf_counter() - start
        rows.append(("SQLite recorder transaction (reading + event)", 1e3 * elapsed / n, "ms"))

        specimens = 500
        rng = np.random.default_rng(1)
        lines = ["sample,step,region,quantity,value,unit"]
        for k in range(specimens):
            for step in range(1, 7):
                for region in ("irr", "non"):
                    lines.append(f"P-{k:04d},{step},{region},length,{rng.uniform(15, 40):.3f},mm")
        csv_path = Path(tmp) / "big.csv"
        csv_path.write_text("\n".join(lines) + "\n")
        start = time.perf_counter()
        import_measurements(db, csv_path, ACTOR, create_in_batch="B")
        rows.append((f"CSV import, {len(lines) - 1} rows", time.perf_counter() - start, "s"))

        start = time.perf_counter()
        with db.read() as session:
            table2(specimen_values(session))
        rows.append(
            (f"Table 2 over {specimens} specimens", 1e3 * (time.perf_counter() - start), "ms")
        )
        db.dispose()
    return rows
