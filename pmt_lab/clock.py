"""Clocks the station runs on: the system clock, a scaled clock and a virtual clock.

Every wait that belongs to the lab's time (an exposure, a swelling interval, a balance
settling) goes through a :class:`Clock`; protocol steps and simulators never call
:func:`asyncio.sleep` or :func:`time.monotonic` themselves. All clocks share one API:

- :meth:`Clock.monotonic` — time in s for timing (only differences are meaningful);
- :meth:`Clock.now` — timezone-aware UTC wall time, for records;
- :meth:`Clock.sleep` — wait this clock's time.

:class:`SystemClock` is the bench. :class:`ScaledClock` is a simulator's speed switch for
standalone runs. :class:`VirtualClock` is for dry runs and tests: time stands still while
any task that uses the clock is busy, and jumps to the next deadline the moment every such
task waits on the clock — a 12 h swelling passes in milliseconds, with events in the same
order as on the bench. Transport read timeouts are *not* on this clock: they guard real
I/O and run on wall time, and a task awaiting a device is busy, so virtual time does not
run past it. Nothing here touches a device, a file or a screen.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import heapq
import itertools
import logging
import time
import weakref
from collections.abc import AsyncIterator
from typing import Protocol, runtime_checkable

logger = logging.getLogger(__name__)


@runtime_checkable
class Clock(Protocol):
    """What the station needs from a clock; all times in s."""

    def monotonic(self) -> float:
        """Return a monotonic time in s (only differences are meaningful)."""
        ...

    def now(self) -> dt.datetime:
        """Return the current time as an aware UTC datetime (for records)."""
        ...

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of this clock's time (zero or negative: just yield)."""
        ...


class SystemClock:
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

    def monotonic(self) -> float:
        """Return ``start`` plus :func:`time.monotonic` time since construction, in s."""
        return self._start + time.monotonic() - self._origin

    def now(self) -> dt.datetime:
        """Return the current UTC time."""
        return dt.datetime.now(dt.UTC)

    async def sleep(self, seconds: float) -> None:
        """Wait on the event loop."""
        await asyncio.sleep(max(0.0, seconds))


class ScaledClock:
    """Wall time sped up by ``speed``: with ``speed=60`` one wall second is one clock minute.

    The speed may change while the clock runs (:meth:`set_speed`, the simulated
    station's fast-forward switch): time stays continuous, and sleepers already waiting
    finish at their deadline in clock time, at the new pace.

    Parameters
    ----------
    speed
        Clock seconds per wall second, > 0.
    start
        The UTC datetime the clock reads at construction (default: now).
    base
        The monotonic time (s) it reads at construction: a simulated station restarted
        goes on from its last checkpoint instead of from 0.
    """

    #: Longest wall-time nap of a sleeper (s), so that a speed change takes effect soon.
    _NAP = 0.25

    def __init__(
        self, speed: float, start: dt.datetime | None = None, *, base: float = 0.0
    ) -> None:
        if not speed > 0:
            raise ValueError(f"speed = {speed!r}: must be > 0")
        self.speed = speed
        self._origin = time.monotonic()
        self._base = float(base)
        start = start if start is not None else dt.datetime.now(dt.UTC)
        self._start = start - dt.timedelta(seconds=self._base)

    def set_speed(self, speed: float) -> None:
        """Change the speed from now on, keeping the clock's time continuous."""
        if not speed > 0:
            raise ValueError(f"speed = {speed!r}: must be > 0")
        self._base = self.monotonic()
        self._origin = time.monotonic()
        self.speed = speed

    def monotonic(self) -> float:
        """Return scaled seconds since construction."""
        return self._base + (time.monotonic() - self._origin) * self.speed

    def now(self) -> dt.datetime:
        """Return the start datetime plus the scaled elapsed time."""
        return self._start + dt.timedelta(seconds=self.monotonic())

    async def sleep(self, seconds: float) -> None:
        """Sleep until ``seconds`` of clock time have passed (``seconds / speed`` wall s)."""
        deadline = self.monotonic() + max(0.0, seconds)
        while True:
            left = deadline - self.monotonic()
            if left <= 0:
                if seconds <= 0:
                    await asyncio.sleep(0)
                return
            await asyncio.sleep(min(left / self.speed, self._NAP))


#: Event-loop turns the virtual clock waits, once every user is asleep, before it jumps:
#: lets tasks created just before the last one slept reach their first sleep.
_SETTLE_TURNS = 3


class VirtualClock:
    """Discrete-event time: jumps to the next deadline once every actor is waiting.

    *Actors* are the tasks registered with :meth:`register` (the protocol run). Time
    stands still while an actor is busy, and jumps to the earliest sleeper's deadline
    once every actor is asleep on the clock or inside :meth:`waiting` (awaiting a device
    whose simulator is itself asleep on the clock, say a balance settling). Tasks that
    are not actors (simulators, a printer exposing in the background) sleep on the
    clock but never hold it back. With no actors at all, time jumps whenever something
    sleeps.

    Parameters
    ----------
    start
        Protocol time to start at, in s (a resumed dry run continues its own time).
    wall_start
        UTC datetime of virtual time 0 (so a resumed run, starting later, keeps its wall
        times in order); default 2026-01-01T00:00Z, reproducible.
    settle_turns
        Event-loop turns to wait, once everyone waits, before jumping.
    idle_jumps
        Whether time jumps when there are no actors at all (a dry run between its
        steps); ``False`` keeps it still until an actor runs (an app waiting for its
        technician, whose simulators would otherwise race through virtual time).
    """

    def __init__(
        self,
        start: float = 0.0,
        wall_start: dt.datetime | None = None,
        *,
        settle_turns: int = _SETTLE_TURNS,
        idle_jumps: bool = True,
    ) -> None:
        self._now = float(start)
        self._idle_jumps = idle_jumps
        self._settle_turns = settle_turns
        self._wall_start = wall_start or dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
        self._start = float(start)
        self._sleepers: list[tuple[float, int, asyncio.Future[None], asyncio.Task[object]]] = []
        self._order = itertools.count()
        self._users: weakref.WeakSet[asyncio.Task[object]] = weakref.WeakSet()
        self._asleep: weakref.WeakSet[asyncio.Task[object]] = weakref.WeakSet()
        self._advance_scheduled = False

    def monotonic(self) -> float:
        """Return the virtual time in s."""
        return self._now

    def now(self) -> dt.datetime:
        """Return the wall time matching :meth:`monotonic`."""
        return self._wall_start + dt.timedelta(seconds=self._now)

    @property
    def epoch(self) -> dt.datetime:
        """The UTC datetime of virtual time 0."""
        return self._wall_start

    def advance(self, seconds: float) -> None:
        """Move the time forward by ``seconds`` (>= 0), waking sleepers now due."""
        if seconds < 0:
            raise ValueError(f"seconds = {seconds!r}: the clock cannot go backwards")
        self._now += seconds
        while self._sleepers and self._sleepers[0][0] <= self._now:
            _, _, future, task = heapq.heappop(self._sleepers)
            if not future.done():
                self._asleep.discard(task)
                future.set_result(None)

    def register(self, task: asyncio.Task[object] | None = None) -> None:
        """Make ``task`` (default: the current one) an actor: busy, it holds time back."""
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

    @contextlib.asynccontextmanager
    async def waiting(self) -> AsyncIterator[None]:
        """Let the current actor's await (on a simulated device) not hold time back."""
        task = asyncio.current_task()
        if task is None or task not in self._users:
            yield
            return
        self._asleep.add(task)
        self._maybe_advance()
        try:
            yield
        finally:
            self._asleep.discard(task)

    def _everyone_asleep(self) -> bool:
        if not self._users and not self._idle_jumps:
            return False
        return bool(self._sleepers) and all(t in self._asleep for t in self._users)

    def _maybe_advance(self) -> None:
        if self._advance_scheduled or not self._everyone_asleep():
            return
        self._advance_scheduled = True
        asyncio.get_running_loop().call_soon(self._settle, self._settle_turns)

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
        # Sleepers that are not actors may finish without sleeping again: look again once
        # the woken tasks have run.
        self._maybe_advance()
