"""Clocks the station runs on: the wall clock, a scaled clock and a virtual clock.

Every wait that belongs to the lab's time (an exposure, a swelling interval, a balance's
settling) goes through a :class:`Clock`, so that a simulator or a dry run can make 12 h pass
in milliseconds. Transport read timeouts are *not* on this clock: they guard real I/O and
always run on wall time. Nothing here touches a device, a file or a screen.
"""

from __future__ import annotations

import asyncio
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
    """A clock that only moves when someone sleeps on it or calls :meth:`advance`.

    ``sleep(dt)`` jumps the time to the sleeper's deadline at once (time never goes
    backwards), then yields to the event loop. This is exact for one sequential actor — a
    protocol run, or a driver and a simulator taking turns — which is what dry runs and
    tests are; concurrent sleepers each see their own deadline reached.

    Parameters
    ----------
    start
        The UTC datetime at virtual time 0 (default 2026-01-01T00:00Z, so runs are
        reproducible).
    """

    def __init__(self, start: datetime | None = None) -> None:
        self._t = 0.0
        self._start = start if start is not None else datetime(2026, 1, 1, tzinfo=UTC)

    def monotonic(self) -> float:
        """Return the virtual time in s since construction."""
        return self._t

    def now(self) -> datetime:
        """Return the start datetime plus the virtual time."""
        return self._start + timedelta(seconds=self._t)

    def advance(self, seconds: float) -> None:
        """Move the time forward by ``seconds`` (>= 0)."""
        if seconds < 0:
            raise ValueError(f"seconds = {seconds!r}: the clock cannot go backwards")
        self._t += seconds

    async def sleep(self, seconds: float) -> None:
        """Jump to ``now + seconds`` and yield once."""
        if seconds > 0:
            self._t += seconds
        await asyncio.sleep(0)
