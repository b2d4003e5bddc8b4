"""Sweeps on Dask: the speed-up of 2 local workers over 1, and the per-task overhead.

Speed-up: the same six real points (a one-ring 15 mm dome on the coarse mesh, shrink ×
rod width) are swept from an empty cache on a LocalCluster of 1 worker and of 2 workers
(cluster start-up included, as a user sees it), plus the serial reference (no Dask). The
figures are wall times and the CPU time of the worker processes (reaped children), which
a loaded machine inflates less.

Overhead: points that fail at once (an impossible shrink: the work is a few ms) go
through the client, scheduler and a worker, and their record comes back; the wall time
per point beyond the serial time of the same calls is the per-task overhead of Dask plus
pickling the point and its record. The cluster's start-up is reported on its own.

``PMT_BENCH_SWEEP_POINTS`` (default 40) sets the number of instant points.
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

REAL = {
    "target": "dome",
    "resolution": "coarse",
    "design": {"rings": 1, "diagonal": 15.0, "shrink": [0.4, 0.42, 0.45], "rod_width": [0.3, 0.35]},
}
INSTANT = int(os.environ.get("PMT_BENCH_SWEEP_POINTS", "40"))


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _sweep(workers: int | None, serial: bool) -> tuple[float, float]:
    from pmt_lab.db.store import FileStore
    from pmt_lab.sweeps.runner import run_sweep
    from pmt_lab.sweeps.spec import expand, parse_spec
    from pmt_lab.sweeps.store import PointCache

    spec = parse_spec(REAL)
    points = expand(spec, Path.cwd())
    with tempfile.TemporaryDirectory() as tmp:
        cache = PointCache(Path(tmp) / "points", FileStore(Path(tmp) / "files"))
        cpu = _children_cpu() + (time.process_time() if serial else 0.0)
        began = time.perf_counter()
        outcome = run_sweep(spec, points, cache, workers=workers, dashboard=None, serial=serial)
        wall = time.perf_counter() - began
        cpu = _children_cpu() + (time.process_time() if serial else 0.0) - cpu
    assert (outcome.table["status"] == "ok").all(), outcome.table["error"].tolist()
    return wall, cpu


def _overhead(workers: int) -> tuple[float, float, float]:
    """(cluster start-up s, Dask wall per instant point s, serial s per instant point)."""
    from pmt_lab.sweeps.point import run_point
    from pmt_lab.sweeps.runner import dask_client
    from pmt_lab.sweeps.spec import expand, parse_spec

    spec = parse_spec(
        {
            "target": "dome",
            "design": {"rings": 1, "diagonal": 15.0, "shrink": 0.7},
            "model": {"rod_modulus": [700.0 + i for i in range(INSTANT)]},
        }
    )
    points = expand(spec, Path.cwd())
    began = time.perf_counter()
    for point in points:
        assert run_point(point)["status"] == "failed"
    serial = (time.perf_counter() - began) / len(points)
    began = time.perf_counter()
    with dask_client(None, workers, None, lambda message: None) as client:
        client.wait_for_workers(workers)
        start = time.perf_counter() - began
        client.gather(client.map(run_point, points[:workers], pure=False))  # warm imports
        began = time.perf_counter()
        records = client.gather(client.map(run_point, points, key=[p.key for p in points]))
        wall = (time.perf_counter() - began) / len(points)
    assert all(r["status"] == "failed" for r in records)
    return start, wall, serial


def main() -> list[tuple[str, float, str]]:
    rows: list[tuple[str, float, str]] = []
    serial_wall, serial_cpu = _sweep(None, serial=True)
    one_wall, one_cpu = _sweep(1, serial=False)
    two_wall, two_cpu = _sweep(2, serial=False)
    rows += [
        ("6 points serial (no Dask): wall", serial_wall, "s"),
        ("6 points serial: CPU", serial_cpu, "s"),
        ("6 points, LocalCluster 1 worker: wall", one_wall, "s"),
        ("6 points, 1 worker: worker CPU", one_cpu, "s"),
        ("6 points, LocalCluster 2 workers: wall", two_wall, "s"),
        ("6 points, 2 workers: worker CPU", two_cpu, "s"),
        ("speed-up 2 workers vs 1 (wall)", one_wall / two_wall, "x"),
        ("cores on this machine", float(os.cpu_count() or 1), ""),
        ("load average (1 min) at the end", os.getloadavg()[0], ""),
    ]
    start, wall, serial = _overhead(2)
    rows += [
        ("LocalCluster(2) start-up", start, "s"),
        (f"instant point through Dask, 2 workers ({INSTANT} points)", wall * 1e3, "ms"),
        ("the same point called directly", serial * 1e3, "ms"),
        ("per-task overhead (Dask wall x 2 workers - direct)", (wall * 2 - serial) * 1e3, "ms"),
    ]
    return rows


if __name__ == "__main__":
    for what, value, unit in main():
        print(f"{what:<60} {value:>10.4g} {unit}", file=sys.stdout)
