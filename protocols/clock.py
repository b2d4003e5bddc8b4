"""Clocks that protocol steps time themselves against.

Steps never call :func:`asyncio.sleep` or :func:`time.monotonic` directly; they get a
clock. Both clocks have the same API:

- :meth:`Clock.now` — protocol time in s, monotonic, for timing;
- :meth:`Clock.wall` — timezone-aware UTC wall time, for records;
- :meth:`Clock.sleep` — wait protocol time.

:class:`RealClock` is the bench. :class:`VirtualClock` is for dry runs and tests: time
stands still while any task that uses the clock is busy, and jumps to the next deadline
the moment every such task is waiting on the clock — so a 12 h swelling passes in
milliseconds, in the same order of events as on the bench. Device I/O keeps real
timeouts: a task awaiting a device is busy, so the virtual clock does not advance past it.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import heapq
import itertools
import logging
import time
import weakref
from typing import Protocol

logger = logging.getLogger(__name__)


class Clock(Protocol):
    """What steps may ask of a clock."""

    def now(self) -> float:
        """Return protocol time in s (monotonic; only differences are meaningful)."""

    def wall(self) -> dt.datetime:
        """Return the wall time, timezone-aware UTC."""

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of protocol time."""


class RealClock:
    """The bench clock: monotonic time for timing, the system clock for records.

    Parameters
    ----------
    start
        Protocol time (s) at construction. A run resumed after its process died
        continues from its last checkpoint plus the wall time that passed since.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._start = float(start)
        self._origin = time.monotonic()

    def now(self) -> float:
        """Return protocol time: ``start`` plus monotonic time since construction."""
        return self._start + time.monotonic() - self._origin

    def wall(self) -> dt.datetime:
        """Return the current UTC time."""
        return dt.datetime.now(dt.UTC)

    async def sleep(self, seconds: float) -> None:
        """Wait on the event loop."""
        await asyncio.sleep(max(0.0, seconds))


#: Event-loop turns the virtual clock waits, once every user is asleep, before it jumps:
#: lets tasks created just before the last one slept reach their first sleep.
_SETTLE_TURNS = 3


class VirtualClock:
    """Discrete-event time: jumps to the next deadline once every user is waiting.

    Parameters
    ----------
    start
        Protocol time to start at, in s (a resumed dry run continues its own time).
    wall_start
        Wall time that corresponds to ``start``; default 2026-01-01T00:00Z, so records
        of a dry run are recognisable and reproducible.
    """

    def __init__(self, start: float = 0.0, wall_start: dt.datetime | None = None) -> None:
        self._now = float(start)
        self._wall_start = wall_start or dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
        self._start = float(start)
        self._sleepers: list[tuple[float, int, asyncio.Future[None], asyncio.Task[object]]] = []
        self._order = itertools.count()
        self._users: weakref.WeakSet[asyncio.Task[object]] = weakref.WeakSet()
        self._asleep: weakref.WeakSet[asyncio.Task[object]] = weakref.WeakSet()
        self._advance_scheduled = False

    def now(self) -> float:
        """Return virtual protocol time in s."""
        return self._now

    def wall(self) -> dt.datetime:
        """Return the wall time matching :meth:`now`."""
        return self._wall_start + dt.timedelta(seconds=self._now - self._start)

    def register(self, task: asyncio.Task[object] | None = None) -> None:
        """Count ``task`` (default: the current one) as a user before its first sleep.

        A user the clock does not yet know about cannot hold time back; register tasks
        that will sleep but first wait on something else.
        """
        task = task or asyncio.current_task()
        if task is not None and task not in self._users:
            self._users.add(task)
            task.add_done_callback(self._on_user_done)

    def _on_user_done(self, task: asyncio.Task[object]) -> None:
        self._users.discard(task)
        self._asleep.discard(task)
        self._maybe_advance()

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of virtual time (at least one event-loop turn)."""
        task = asyncio.current_task()
        if task is None:
            raise RuntimeError("VirtualClock.sleep must be awaited inside a task")
        self.register(task)
        loop = asyncio.get_running_loop()
        future: asyncio.Future[None] = loop.create_future()
        deadline = self._now + max(0.0, seconds)
        heapq.heappush(self._sleepers, (deadline, next(self._order), future, task))
        self._asleep.add(task)
        self._maybe_advance()
        try:
            await future
        finally:
            self._asleep.discard(task)
            if not future.done():
                future.cancel()  # cancelled sleeper: its deadline no longer holds time

    def _everyone_asleep(self) -> bool:
        return bool(self._sleepers) and all(t in self._asleep for t in self._users)

    def _maybe_advance(self) -> None:
        if self._advance_scheduled or not self._everyone_asleep():
            return
        self._advance_scheduled = True
        asyncio.get_running_loop().call_soon(self._settle, _SETTLE_TURNS)

    def _settle(self, turns_left: int) -> None:
        if not self._everyone_asleep():
            self._advance_scheduled = False
            return
        if turns_left > 0:
            asyncio.get_running_loop().call_soon(self._settle, turns_left - 1)
            return
        self._advance_scheduled = False
        self._wake_next()

    def _wake_next(self) -> None:
        while self._sleepers and self._sleepers[0][2].done():
            heapq.heappop(self._sleepers)  # cancelled
        if not self._sleepers:
            return
        deadline = self._sleepers[0][0]
        self._now = max(self._now, deadline)
        while self._sleepers and self._sleepers[0][0] <= self._now:
            _, _, future, task = heapq.heappop(self._sleepers)
            if not future.done():
                self._asleep.discard(task)  # awake from now on, even before it runs
                future.set_result(None)
