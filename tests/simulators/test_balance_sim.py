"""The MT-SICS driver against the balance simulator over a real pty and a real socket."""

from __future__ import annotations

import time
from collections.abc import AsyncIterator

import pytest

from pmt_lab.clock import VirtualClock
from pmt_lab.drivers.errors import BalanceError
from pmt_lab.drivers.mt_sics import MettlerToledoBalance
from pmt_lab.drivers.transport import SerialTransport
from pmt_lab.simulators.balance import BalanceSimulator
from pmt_lab.simulators.faults import Fault
from pmt_lab.simulators.physics import Settling, SwellingFilm
from pmt_lab.simulators.server import InProcessTransport, serve_pty, serve_socket

TIMEOUT = 0.3
STABLE_TIMEOUT = 0.6


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def sim(clock: VirtualClock) -> BalanceSimulator:
    return BalanceSimulator(clock, seed=1)


@pytest.fixture(params=["pty", "socket"])
async def balance(
    request: pytest.FixtureRequest, sim: BalanceSimulator
) -> AsyncIterator[MettlerToledoBalance]:
    server = await (serve_pty(sim) if request.param == "pty" else serve_socket(sim))
    driver = MettlerToledoBalance(
        SerialTransport(server.url, "balance"), timeout=TIMEOUT, stable_timeout=STABLE_TIMEOUT
    )
    await driver.open()
    try:
        yield driver
    finally:
        await driver.close()
        await server.close()


async def test_identity_and_commands(balance: MettlerToledoBalance) -> None:
    assert balance.info is not None
    assert balance.info.model == "SIM205"
    assert balance.info.capacity == 220.0
    assert balance.commands is not None and "SIR" in balance.commands


async def test_settling_dynamic_then_stable(
    balance: MettlerToledoBalance, sim: BalanceSimulator, clock: VirtualClock
) -> None:
    sim.place(10.0)
    first = await balance.weigh_immediately()
    assert not first.stable
    stable = await balance.weigh()  # the simulator waits on its clock until settled
    assert stable.stable
    assert stable.mass == pytest.approx(10.0, abs=0.0003)
    settle = Settling().settle_time(sim.config.stability_band)
    assert clock.monotonic() == pytest.approx(settle, abs=0.01)
    assert (await balance.weigh_immediately()).stable


async def test_zero_and_tare_change_the_net_reading(
    balance: MettlerToledoBalance, sim: BalanceSimulator, clock: VirtualClock
) -> None:
    sim.place(5.0)
    clock.advance(30)
    assert await balance.tare() == pytest.approx(5.0, abs=0.0003)
    assert (await balance.weigh()).mass == pytest.approx(0.0, abs=0.0003)
    assert await balance.tare_weight() == pytest.approx(5.0, abs=0.0003)
    await balance.clear_tare()
    assert (await balance.weigh()).mass == pytest.approx(5.0, abs=0.0003)
    await balance.zero()
    assert (await balance.weigh()).mass == pytest.approx(0.0, abs=0.0003)


async def test_swelling_film_mass_rises_toward_equilibrium(
    balance: MettlerToledoBalance, sim: BalanceSimulator, clock: VirtualClock
) -> None:
    film = SwellingFilm(immersed_at=0.0)
    sim.place_film(film)
    masses = []
    for _ in range(8):
        clock.advance(2 * 3600)
        masses.append((await balance.weigh()).mass)
    assert all(b > a for a, b in zip(masses[:4], masses[1:5], strict=True))
    assert masses[-1] == pytest.approx(film.equilibrium_mass, rel=1e-3)
    assert abs(masses[-1] - masses[-2]) / masses[-1] < 1e-3  # constant mass after ~14 h
    assert film.equilibrium_mass / film.dry_mass == pytest.approx(
        1 + (1.7**3 - 1) * 1.0126 / 1.05, rel=1e-3
    )


async def test_stream(balance: MettlerToledoBalance, sim: BalanceSimulator) -> None:
    sim.place(1.0)
    count = 0
    async for reading in balance.stream():
        assert reading.mass == pytest.approx(1.0, abs=0.02)
        count += 1
        if count == 5:
            break
    # The channel is usable again after the stream ended with "@".
    assert (await balance.weigh_immediately()).unit == "g"


@pytest.mark.parametrize(
    ("fault", "code"),
    [
        (Fault.TIMEOUT, "TIMEOUT"),
        (Fault.GARBAGE, "GARBLED"),
        (Fault.BUSY, "S I"),
        (Fault.OVERLOAD, "S +"),
        (Fault.NEVER_STABLE, "S I"),
    ],
)
async def test_faults_become_typed_errors_within_the_timeout(
    balance: MettlerToledoBalance, sim: BalanceSimulator, fault: Fault, code: str
) -> None:
    sim.place(1.0)
    sim.faults.inject(fault, count=1)
    start = time.monotonic()
    with pytest.raises(BalanceError) as info:
        await balance.weigh()
    assert time.monotonic() - start < STABLE_TIMEOUT + 1.5  # margin for a loaded CI host
    assert info.value.code == code
    # One-shot fault: the next weighing works (stale bytes from a late reply are dropped,
    # and after a timeout the pending command is cancelled with C first).
    sim.faults.clear()
    assert (await balance.weigh()).mass == pytest.approx(1.0, abs=0.001)
    if fault is Fault.TIMEOUT:
        assert sim.commands_seen[-2:] == ["C", "S"]


async def test_disconnect_over_socket_is_detected_and_reconnectable(
    sim: BalanceSimulator,
) -> None:
    server = await serve_socket(sim)
    driver = MettlerToledoBalance(SerialTransport(server.url, "balance"), timeout=TIMEOUT)
    await driver.open()
    try:
        sim.faults.inject(Fault.DISCONNECT, count=1)
        with pytest.raises(BalanceError) as info:
            await driver.weigh_immediately()
        assert info.value.code in {"DISCONNECTED", "TIMEOUT"}
        with pytest.raises(BalanceError) as again:
            await driver.weigh_immediately()
        assert again.value.is_disconnected or again.value.is_timeout
        await driver.reconnect()
        assert (await driver.weigh_immediately()).unit == "g"
    finally:
        await driver.close()
        await server.close()


async def test_disconnect_over_pty_is_detected(sim: BalanceSimulator) -> None:
    server = await serve_pty(sim)
    driver = MettlerToledoBalance(SerialTransport(server.url, "balance"), timeout=TIMEOUT)
    await driver.open()
    try:
        sim.faults.inject(Fault.DISCONNECT)
        with pytest.raises(BalanceError) as info:
            await driver.weigh_immediately()
        assert info.value.code in {"DISCONNECTED", "TIMEOUT"}
        await driver.safe_state()  # never raises for a lost balance
    finally:
        await driver.close()
        await server.close()


async def test_in_process_transport(sim: BalanceSimulator) -> None:
    driver = MettlerToledoBalance(InProcessTransport(sim, "balance"), timeout=TIMEOUT)
    async with driver:
        sim.place(3.0)
        assert (await driver.weigh()).mass == pytest.approx(3.0, abs=0.0003)
        sim.faults.inject(Fault.DISCONNECT, count=1)
        with pytest.raises(BalanceError) as info:
            await driver.weigh()
        assert info.value.is_disconnected
        await driver.reconnect()
        assert (await driver.weigh()).stable


async def test_unknown_command_gets_es(balance: MettlerToledoBalance) -> None:
    balance.commands = None  # skip the driver's own I0 check
    replies_error = None
    try:
        await balance.exchange("XYZ")
    except BalanceError as exc:
        replies_error = exc
    assert replies_error is not None and replies_error.code == "ES"


def test_noise_is_seeded() -> None:
    def readings(seed: int) -> list[str]:
        clock = VirtualClock()
        sim = BalanceSimulator(clock, seed=seed)
        sim.place(1.0)
        clock.advance(60)
        return [sim._weight_line("S", True) for _ in range(5)]

    assert readings(3) == readings(3)
    assert readings(3) != readings(4)
