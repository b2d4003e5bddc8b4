"""Clocks: the virtual clock orders concurrent sleepers, lets actors hold time while busy,
and lets a simulated device settle; the scaled clock speeds time up."""

from __future__ import annotations

import asyncio
import time
from datetime import UTC, datetime

import pytest

from pmt_lab.clock import Clock, ScaledClock, SystemClock, VirtualClock


async def test_twelve_hours_pass_at_once() -> None:
    clock = VirtualClock()
    await clock.sleep(12 * 3600)
    assert clock.monotonic() == 12 * 3600
    assert clock.now().isoformat() == "2026-01-01T12:00:00+00:00"


async def test_concurrent_sleepers_wake_in_deadline_order() -> None:
    clock = VirtualClock()
    log: list[tuple[float, str]] = []

    async def ticker() -> None:
        for _ in range(5):
            await clock.sleep(1.0)
            log.append((clock.monotonic(), "tick"))

    async def exposure() -> None:
        await clock.sleep(2.5)
        log.append((clock.monotonic(), "end"))

    await asyncio.gather(ticker(), exposure())
    assert log == [
        (1.0, "tick"),
        (2.0, "tick"),
        (2.5, "end"),
        (3.0, "tick"),
        (4.0, "tick"),
        (5.0, "tick"),
    ]


async def test_a_task_busy_with_io_holds_time_back() -> None:
    clock = VirtualClock()
    reply = asyncio.Event()
    seen: list[float] = []

    async def device() -> None:  # not a clock user: answers after a few loop turns
        for _ in range(20):
            await asyncio.sleep(0)
        reply.set()

    async def step() -> None:
        clock.register()
        await reply.wait()  # awaiting the device, not the clock
        seen.append(clock.monotonic())

    async def countdown() -> None:
        await clock.sleep(90)
        seen.append(clock.monotonic())

    await asyncio.gather(device(), step(), countdown())
    assert seen == [0.0, 90.0]


async def test_cancelled_sleep_releases_its_deadline() -> None:
    clock = VirtualClock()
    long = asyncio.create_task(clock.sleep(1e6))
    await asyncio.sleep(0)
    long.cancel()
    with pytest.raises(asyncio.CancelledError):
        await long
    await clock.sleep(5)
    assert clock.monotonic() == 5


async def test_resumed_clock_continues_its_time() -> None:
    clock = VirtualClock(start=100.0)
    await clock.sleep(1)
    assert clock.monotonic() == 101.0
    assert clock.now().isoformat() == "2026-01-01T00:01:41+00:00"  # epoch + 101 s


async def test_real_clock_has_the_same_api() -> None:
    clock = SystemClock()
    before = clock.monotonic()
    await clock.sleep(0)
    assert clock.monotonic() >= before and clock.now().tzinfo is not None


async def test_advance_wakes_due_sleepers_and_refuses_to_go_back() -> None:
    clock = VirtualClock()
    clock.advance(10)
    assert clock.monotonic() == 10
    with pytest.raises(ValueError, match="cannot go backwards"):
        clock.advance(-1)


async def test_an_actor_waiting_on_a_settling_simulator_lets_time_run() -> None:
    clock = VirtualClock()
    request: asyncio.Queue[str] = asyncio.Queue()
    reply: asyncio.Queue[float] = asyncio.Queue()

    async def balance_simulator() -> None:  # not an actor: settles 4 s on the clock
        await request.get()
        await clock.sleep(4.0)
        await reply.put(clock.monotonic())

    async def protocol() -> float:
        clock.register()
        await clock.sleep(10.0)
        await request.put("S")
        async with clock.waiting():
            stable_at = await reply.get()
        await clock.sleep(1.0)
        return stable_at

    sim = asyncio.create_task(balance_simulator())
    assert await asyncio.create_task(protocol()) == 14.0
    assert clock.monotonic() == 15.0
    await sim


async def test_a_busy_actor_without_waiting_holds_a_simulator_back() -> None:
    clock = VirtualClock()
    woke: list[float] = []

    async def simulator() -> None:
        await clock.sleep(4.0)
        woke.append(clock.monotonic())

    async def protocol() -> None:
        clock.register()
        sim = asyncio.create_task(simulator())
        for _ in range(50):  # busy (not on the clock) for many loop turns
            await asyncio.sleep(0)
        assert woke == [] and clock.monotonic() == 0.0
        await clock.sleep(5.0)
        await sim

    await asyncio.create_task(protocol())
    assert woke == [4.0] and clock.monotonic() == 5.0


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


async def test_scaled_clock_speed_changes_keep_time_continuous() -> None:
    clock = ScaledClock(1000.0)
    await clock.sleep(10)
    before = clock.monotonic()
    clock.set_speed(2000.0)
    assert clock.monotonic() >= before  # no jump back
    t0 = clock.monotonic()
    await clock.sleep(20)  # 10 ms of wall time at the new speed
    assert clock.monotonic() - t0 >= 20
    with pytest.raises(ValueError):
        clock.set_speed(0)


async def test_virtual_clock_can_stand_still_without_actors() -> None:
    import asyncio

    clock = VirtualClock(idle_jumps=False)
    sleeper = asyncio.ensure_future(clock.sleep(60))
    for _ in range(20):
        await asyncio.sleep(0)
    assert clock.monotonic() == 0 and not sleeper.done()  # nobody acts: time stands still

    async def actor() -> None:
        await clock.sleep(120)

    task = asyncio.ensure_future(actor())
    clock.register(task)
    await task
    assert clock.monotonic() == 120 and sleeper.done()
