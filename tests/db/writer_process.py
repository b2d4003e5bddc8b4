"""A separate station process writing measurements, for the crash and concurrency tests.

Usage: ``python writer_process.py URL WRITER_ID TRANSACTIONS ROWS [--pause-mid TX]``.
Each transaction writes ROWS measurements tagged ``<writer>-tx<n>`` and one event, one
row at a time (flushing each), and prints ``committed <n>`` after it commits. Before it
starts it prints ``ready`` and waits for a line on stdin, so several writers start
together. With ``--pause-mid TX`` it prints ``mid <TX>`` half-way through transaction TX
and blocks on stdin, so the test can kill it with the transaction open.
"""

from __future__ import annotations

import argparse
import sys

from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Measurement
from pmt_lab.db.repository import Actor, find_sample, record_event


def main() -> int:
    """Write as told; see the module docstring."""
    parser = argparse.ArgumentParser()
    parser.add_argument("url")
    parser.add_argument("writer")
    parser.add_argument("transactions", type=int)
    parser.add_argument("rows", type=int)
    parser.add_argument("--pause-mid", type=int, default=-1)
    args = parser.parse_args()
    settings = load_settings(overrides={"database.url": args.url}).settings
    db = open_database(settings, migrate=False)
    actor = Actor(operator=f"op-{args.writer}", station=f"station-{args.writer}")
    print("ready", flush=True)
    sys.stdin.readline()
    for tx in range(args.transactions):
        tag = f"{args.writer}-tx{tx}"
        with db.write() as session:
            sample = find_sample(session, "S-1")
            assert sample is not None
            for row in range(args.rows):
                session.add(
                    Measurement(
                        sample_id=sample.id,
                        step=2,
                        quantity="mass",
                        region="non",
                        value=1.0 + row,
                        unit="g",
                        instrument=tag,
                        operator=actor.operator,
                        station=actor.station,
                        source="instrument",
                    )
                )
                session.flush()
                if tx == args.pause_mid and row == args.rows // 2:
                    print(f"mid {tx}", flush=True)
                    sys.stdin.readline()
            record_event(session, actor, "weighing.recorded", {"tag": tag}, sample_id=sample.id)
        print(f"committed {tx}", flush=True)
    db.dispose()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
