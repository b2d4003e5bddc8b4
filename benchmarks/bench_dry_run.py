"""The simulated dry run's wall time (goal: well under 30 s on 2 cores).

Run with ``.venv/bin/python benchmarks/run.py dry_run``.
"""

from __future__ import annotations

import asyncio
import tempfile
import time
from pathlib import Path

from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.repository import Actor
from pmt_lab.dryrun import DryRunConfig, run_dry


def main() -> list[tuple[str, float, str]]:
    """Return (what, value, unit) rows."""
    rows: list[tuple[str, float, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.sqlite'}"
        settings = load_settings(overrides={"database.url": url}).settings
        db = open_database(settings)
        walls = []
        for seed in range(3):
            start = time.perf_counter()
            result = asyncio.run(
                run_dry(db, settings, Actor("bench", "bench"), config=DryRunConfig(seed=seed))
            )
            walls.append(time.perf_counter() - start)
            assert result.status == "completed"
        db.dispose()
    rows.append(("dry run wall time, best of 3", min(walls), "s"))
    rows.append(("dry run wall time, worst of 3", max(walls), "s"))
    rows.append(("protocol time simulated", result.protocol_seconds / 3600, "h"))
    rows.append(("readings stored per run", result.measurements, ""))
    return rows
