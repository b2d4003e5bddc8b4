"""Clocks the station runs on: the wall clock, a scaled clock and a virtual clock.

Every wait that belongs to the lab's time (an exposure, a swelling interval, a balance's
settling) goes through a :class:`Clock`, so that a simulator or a dry run can make 12 h pass
in milliseconds. Transport read timeouts are *not* on this clock: they guard real I/O and
always run on wall time. Nothing here touches a device, a file or a screen.
"""

from __future__ import annotations

import asyncio
import heapq
import time
from datetime import UTC, datetime, timedelta
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """What the station needs from a clock; all times in s."""

    def monotonic(self) -> float:
        """Return a monotonic time in s (only differences are meaningful)."""
        ...

    def now(self) -> datetime:
        """Return the current time as an aware UTC datetime (for records)."""
        ...

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of this clock's time (negative or zero: just yield)."""
        ...


class SystemClock:
    """The wall clock: :func:`time.monotonic`, UTC now and :func:`asyncio.sleep`."""

    def monotonic(self) -> float:
        """Return :func:`time.monotonic` in s."""
        return time.monotonic()

    def now(self) -> datetime:
        """Return the current UTC time."""
        return datetime.now(UTC)

    async def sleep(self, seconds: float) -> None:
        """Sleep ``seconds`` of wall time."""
        await asyncio.sleep(max(0.0, seconds))


class ScaledClock:
    """Wall time sped up by ``speed``: with ``speed=60`` one wall second is one clock minute.

    This is a simulator's speed switch for standalone runs; for tests use
    :class:`VirtualClock`.

    Parameters
    ----------
    speed
        Clock seconds per wall second, > 0.
    start
        The UTC datetime the clock reads at construction (default: now).
    """

    def __init__(self, speed: float, start: datetime | None = None) -> None:
        if not speed > 0:
            raise ValueError(f"speed = {speed!r}: must be > 0")
        self.speed = speed
        self._t0 = time.monotonic()
        self._start = start if start is not None else datetime.now(UTC)

    def monotonic(self) -> float:
        """Return scaled seconds since construction."""
        return (time.monotonic() - self._t0) * self.speed

    def now(self) -> datetime:
        """Return the start datetime plus the scaled elapsed time."""
        return self._start + timedelta(seconds=self.monotonic())

    async def sleep(self, seconds: float) -> None:
        """Sleep ``seconds / speed`` of wall time."""
        await asyncio.sleep(max(0.0, seconds) / self.speed)


class VirtualClock:
    """A discrete-event clock: time only moves when every sleeper is waiting.

    ``sleep(dt)`` registers a wake-up at ``now + dt``. Once the tasks that are ready to run
    have had a few turns of the event loop (so that concurrent actors — a protocol, a
    simulated printer, a balance settling — can all register their own sleeps), the time
    jumps to the earliest deadline and the sleepers due then wake, in deadline order. A 12 h
    swelling passes in milliseconds and concurrent sleepers still see a consistent order of
    events. :meth:`advance` moves the time by hand (waking sleepers now due).

    Parameters
    ----------
    start
        The UTC datetime at virtual time 0 (default 2026-01-01T00:00Z, so runs are
        reproducible).
    settle_turns
        Event-loop turns granted to ready tasks before the time jumps.
    """

    def __init__(self, start: datetime | None = None, settle_turns: int = 8) -> None:
        self._t = 0.0
        self._start = start if start is not None else datetime(2026, 1, 1, tzinfo=UTC)
        self._settle_turns = settle_turns
        self._waiters: list[tuple[float, int, asyncio.Future[None]]] = []
        self._sequence = 0
        self._advancing = False

    def monotonic(self) -> float:
        """Return the virtual time in s since construction."""
        return self._t

    def now(self) -> datetime:
        """Return the start datetime plus the virtual time."""
        return self._start + timedelta(seconds=self._t)

    def advance(self, seconds: float) -> None:
        """Move the time forward by ``seconds`` (>= 0) and wake the sleepers now due."""
        if seconds < 0:
            raise ValueError(f"seconds = {seconds!r}: the clock cannot go backwards")
        self._t += seconds
        self._wake_due()

    def _wake_due(self) -> None:
        while self._waiters and self._waiters[0][0] <= self._t:
            _, _, future = heapq.heappop(self._waiters)
            if not future.done():
                future.set_result(None)

    def _step(self, turns_left: int) -> None:
        loop = asyncio.get_running_loop()
        if turns_left > 0:
            loop.call_soon(self._step, turns_left - 1)
            return
        self._advancing = False
        while self._waiters and self._waiters[0][2].done():  # cancelled sleepers
            heapq.heappop(self._waiters)
        if not self._waiters:
            return
        self._t = max(self._t, self._waiters[0][0])
        self._wake_due()
        if self._waiters:
            self._schedule()

    def _schedule(self) -> None:
        if not self._advancing:
            self._advancing = True
            asyncio.get_running_loop().call_soon(self._step, self._settle_turns)

    async def sleep(self, seconds: float) -> None:
        """Wait until the virtual time reaches ``now + seconds`` (<= 0: just yield)."""
        if seconds <= 0:
            await asyncio.sleep(0)
            return
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._sequence += 1
        heapq.heappush(self._waiters, (self._t + seconds, self._sequence, future))
        self._schedule()
        await future
