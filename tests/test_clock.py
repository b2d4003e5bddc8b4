"""Clocks: the virtual clock orders concurrent sleepers; the scaled clock speeds time up."""

from __future__ import annotations

import asyncio
import time
from datetime import UTC, datetime

import pytest

from pmt_lab.clock import Clock, ScaledClock, SystemClock, VirtualClock


async def test_virtual_clock_orders_concurrent_sleepers() -> None:
    clock = VirtualClock()
    events: list[tuple[str, float]] = []

    async def actor(name: str, delays: list[float]) -> None:
        for delay in delays:
            await clock.sleep(delay)
            events.append((name, clock.monotonic()))

    start = time.monotonic()
    await asyncio.gather(actor("a", [10, 10, 10]), actor("b", [15, 1]), actor("c", [3600 * 12]))
    assert events == [("a", 10), ("b", 15), ("b", 16), ("a", 20), ("a", 30), ("c", 43200)]
    assert [e for e in events if e[0] == "b"] == [("b", 15), ("b", 16)]
    assert clock.monotonic() == 43200
    assert clock.now() == datetime(2026, 1, 1, 12, tzinfo=UTC)
    assert time.monotonic() - start < 1.0


async def test_virtual_clock_advance_wakes_due_sleepers() -> None:
    clock = VirtualClock(settle_turns=10_000)
    woke = asyncio.Event()

    async def sleeper() -> None:
        await clock.sleep(5)
        woke.set()

    task = asyncio.create_task(sleeper())
    await asyncio.sleep(0)
    clock.advance(5)
    await asyncio.wait_for(woke.wait(), 1)
    await task
    with pytest.raises(ValueError):
        clock.advance(-1)


async def test_cancelled_sleeper_does_not_stop_the_clock() -> None:
    clock = VirtualClock()
    task = asyncio.create_task(clock.sleep(100))
    await asyncio.sleep(0)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    await clock.sleep(1)
    assert clock.monotonic() in (1, 100)


async def test_scaled_and_system_clocks() -> None:
    clocks: list[Clock] = [SystemClock(), ScaledClock(1000.0)]
    fast = clocks[1]
    t0 = fast.monotonic()
    await fast.sleep(20)  # 20 ms of wall time
    assert fast.monotonic() - t0 >= 19
    assert clocks[0].now().tzinfo is UTC
    with pytest.raises(ValueError):
        ScaledClock(0)
