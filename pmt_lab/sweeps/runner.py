"""
runner.py
---------

Running a sweep: the points not yet in the cache go to Dask as one task each (a
:class:`distributed.LocalCluster` sized to the machine, or an existing cluster by its
scheduler address); each finished point is kept the moment it arrives, so an interrupted
sweep loses only the points in flight. Then the results table (sorted by predicted mean
deviation), the plots and the summary.

The tasks' keys are the points' content keys: two clients submitting the same point to
one cluster share the computation.
"""

from __future__ import annotations

import importlib
import logging
import math
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from pmt_lab.errors import BadInputError, WorkFailedError
from pmt_lab.sweeps.point import run_point
from pmt_lab.sweeps.spec import Point, SweepSpec
from pmt_lab.sweeps.store import PointCache, make_row

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: Environment of local workers: one thread of BLAS/OpenMP each (the cluster has one
#: single-threaded worker per core; more threads would only contend).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Seconds to wait for a remote scheduler to answer.
CONNECT_TIMEOUT = 30.0


@dataclass
class SweepOutcome:
    """What a sweep did.

    Attributes
    ----------
    table
        Every point's row, sorted by predicted mean deviation (failed points last).
    computed, cached, lost
        Points computed now, taken from the cache, and lost with their worker (recorded
        as failed, not cached: a rerun computes them).
    seconds
        Wall time, s.
    dashboard
        The Dask dashboard URL (None: serial run or no dashboard).
    """

    table: pd.DataFrame
    computed: int
    cached: int
    lost: int
    seconds: float
    dashboard: str | None = None
    swept: list[str] = field(default_factory=list)


class _Tally:
    """Done/failed/remaining and the ETA from the rate of computed points."""

    def __init__(self, total: int, cached: int, say: Progress) -> None:
        self.total = total
        self.done = cached
        self.failed = 0
        self.computed = 0
        self.say = say
        self.began = time.perf_counter()

    def add(self, failed: bool, what: str) -> None:
        self.done += 1
        self.computed += 1
        self.failed += int(failed)
        remaining = self.total - self.done
        elapsed = time.perf_counter() - self.began
        eta = elapsed / self.computed * remaining
        bar_width = 20
        filled = round(bar_width * self.done / self.total) if self.total else bar_width
        bar = "#" * filled + "." * (bar_width - filled)
        self.say(
            f"[{bar}] {self.done}/{self.total} done, {self.failed} failed, {remaining} "
            f"remaining, ETA {_duration(eta)}: {what}"
        )


def _duration(seconds: float) -> str:
    s = int(math.ceil(seconds))
    return (
        f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )


def _describe(point: Point, record: dict[str, Any]) -> str:
    values = ", ".join(f"{k.split('.', 1)[1]}={v}" for k, v in point.swept.items())
    head = f"{point.key[:10]} ({values})" if values else point.key[:10]
    if record["status"] != "ok":
        return f"{head} FAILED {record['error']}"
    return f"{head} mean {record['mean_deviation_pct']:.2f} %"


@contextmanager
def dask_client(
    scheduler: str | None, workers: int | None, dashboard: str | None, say: Progress
) -> Iterator[Any]:
    """A Dask client: on the cluster at ``scheduler``, else on a new LocalCluster.

    Parameters
    ----------
    scheduler
        Address (``tcp://host:8786``) or None for a local cluster.
    workers
        Local cluster: worker processes (default: one per CPU core).
    dashboard
        Local cluster: dashboard address (``:0`` a free port, ``:8787``; None: off).
    say
        Progress lines (the dashboard URL).
    """
    # distributed is untyped: its entry points are taken as Any
    distributed: Any = importlib.import_module("distributed")
    Client, LocalCluster = distributed.Client, distributed.LocalCluster

    # distributed logs every connection at INFO on its own handler: only errors, unless
    # the user asked for more (-v)
    ours = logging.getLogger().getEffectiveLevel()
    logging.getLogger("distributed").setLevel(logging.ERROR if ours >= logging.WARNING else ours)
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise WorkFailedError(
                f"cannot reach the Dask scheduler at {scheduler} ({exc}); is it running, and "
                "is the address right?"
            ) from exc
        try:
            say(f"connected to {scheduler}: {len(client.scheduler_info()['workers'])} workers")
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=dashboard,
        silence_logs=logging.ERROR,
        env=WORKER_ENV,
    )
    try:
        client = Client(cluster)
        try:
            say(f"local Dask cluster: {n} workers")
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_sweep(
    spec: SweepSpec,
    points: list[Point],
    cache: PointCache,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    dashboard: str | None = "127.0.0.1:0",
    serial: bool = False,
    retry_failed: bool = False,
    progress: Progress | None = None,
) -> SweepOutcome:
    """Compute the points missing from ``cache`` and return every point's row.

    Parameters
    ----------
    spec, points
        The sweep and its points (:func:`pmt_lab.sweeps.spec.expand`).
    cache
        Finished points; each point computed now is put there as it arrives.
    scheduler, workers, dashboard
        Where to run (see :func:`dask_client`).
    serial
        Compute in this process, one point after another (no Dask): the reference the
        tests compare with, and a way to debug one point.
    retry_failed
        Compute again the points whose cached record is a failure.
    progress
        Called with one-line progress messages.
    """
    say = progress or (lambda message: None)
    began = time.perf_counter()
    if not points:
        raise BadInputError("the sweep has no points")
    rows: dict[str, dict[str, Any]] = {}
    todo: list[Point] = []
    for point in points:
        if cache.has(point.key):
            row = cache.read(point.key)
            if not (retry_failed and row["status"] != "ok"):
                rows[point.key] = row
                continue
        todo.append(point)
    cached = len(rows)
    say(f"{len(points)} points: {cached} already computed, {len(todo)} to compute")
    tally = _Tally(len(points), cached, say)
    lost = 0
    dashboard_url: str | None = None

    def keep(point: Point, record: dict[str, Any]) -> None:
        rows[point.key] = cache.put(point, record)
        tally.add(record["status"] != "ok", _describe(point, record))

    if todo and serial:
        for point in todo:
            keep(point, run_point(point))
    elif todo:
        as_completed: Any = importlib.import_module("distributed").as_completed

        with dask_client(scheduler, workers, dashboard, say) as client:
            dashboard_url = client.dashboard_link if dashboard is not None or scheduler else None
            if dashboard_url:
                say(f"Dask dashboard: {dashboard_url}")
            by_key = {f"pmt-sweep-{p.key}": p for p in todo}
            futures = client.map(run_point, todo, key=list(by_key), pure=False)
            for future in as_completed(futures):
                point = by_key[future.key]
                if future.status == "finished":
                    keep(point, future.result())
                else:
                    # the worker died or the task was cancelled: recorded, not cached
                    exc = (
                        future.exception()
                        if future.status == "error"
                        else RuntimeError(f"the task was {future.status}")
                    )
                    record = {
                        "status": "failed",
                        "error": f"{type(exc).__name__}: {exc}".splitlines()[0][:500],
                        "files": {},
                    }
                    rows[point.key] = make_row(point, record, {})
                    lost += 1
                    tally.add(True, _describe(point, record))
                future.release()
    table = results_table([rows[p.key] for p in points], points)
    return SweepOutcome(
        table=table,
        computed=len(todo) - lost,
        cached=cached,
        lost=lost,
        seconds=time.perf_counter() - began,
        dashboard=dashboard_url,
        swept=swept_columns(points),
    )


def swept_columns(points: list[Point]) -> list[str]:
    """The table columns the sweep varies (``design.x``, ``model.y``)."""
    names: list[str] = []
    for point in points:
        for name in point.swept:
            if name not in names:
                names.append(name)
    return names


def results_table(rows: list[dict[str, Any]], points: list[Point]) -> pd.DataFrame:
    """The rows as a table sorted by predicted mean deviation (failed points last).

    The swept columns come first after the key, then the numbers, then the rest.
    """
    table = pd.DataFrame(rows)
    ok = table["status"] == "ok"
    table["_rank"] = (~ok).astype(int)
    table = table.sort_values(["_rank", "mean_deviation_pct", "key"], na_position="last")
    table = table.drop(columns="_rank").reset_index(drop=True)
    swept = swept_columns(points)
    first = ["key", "status", *swept, "mean_deviation_pct", "max_deviation_pct", "error"]
    rest = [c for c in table.columns if c not in first]
    return table[[*first, *rest]]
