"""DC2200 and PM100 drivers against the lamp and radiometer simulators."""

from __future__ import annotations

import time
from collections.abc import AsyncIterator

import pytest

from pmt_lab.clock import VirtualClock
from pmt_lab.drivers.dc2200 import ThorlabsDC2200
from pmt_lab.drivers.errors import LampError, RadiometerError
from pmt_lab.drivers.pm100 import ThorlabsPM100
from pmt_lab.drivers.transport import SerialTransport, VisaTransport
from pmt_lab.simulators.faults import Fault
from pmt_lab.simulators.lamp import Dc2200Simulator, Pm100Simulator
from pmt_lab.simulators.server import InProcessTransport, serve_pty, serve_socket

TIMEOUT = 0.3


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def lamp_sim(clock: VirtualClock) -> Dc2200Simulator:
    return Dc2200Simulator(clock, seed=2)


@pytest.fixture(params=["pty", "socket"])
async def lamp(
    request: pytest.FixtureRequest, lamp_sim: Dc2200Simulator
) -> AsyncIterator[ThorlabsDC2200]:
    server = await (serve_pty(lamp_sim) if request.param == "pty" else serve_socket(lamp_sim))
    driver = ThorlabsDC2200(SerialTransport(server.url, "lamp"), timeout=TIMEOUT)
    await driver.open()
    try:
        yield driver
    finally:
        await driver.close()
        await server.close()


async def test_on_off_with_read_back(lamp: ThorlabsDC2200, lamp_sim: Dc2200Simulator) -> None:
    assert lamp_sim.irradiance() == 0.0
    await lamp.set_current(0.7)
    await lamp.set_output(True)
    assert await lamp.is_on()
    assert await lamp.measured_current() == pytest.approx(0.7, rel=1e-3)
    await lamp.safe_state()
    assert not lamp_sim.output_on
    assert "SOURCE1:CCURENT:CURRENT 0.7000" in lamp_sim.received


async def test_lamp_warms_up_and_droops(
    lamp: ThorlabsDC2200, lamp_sim: Dc2200Simulator, clock: VirtualClock
) -> None:
    await lamp.set_current(0.7)
    await lamp.set_output(True)
    cold = lamp_sim.irradiance()
    assert cold == pytest.approx(20.0, rel=1e-3)
    clock.advance(300)
    warm = lamp_sim.irradiance()
    assert warm < cold and warm == pytest.approx(20.0 * (1 - 0.04), rel=0.01)


async def test_misspelt_header_is_refused_like_the_real_controller(
    lamp: ThorlabsDC2200,
) -> None:
    with pytest.raises(LampError) as info:
        await lamp.scpi.write("SOURCE1:CCURRENT:CURRENT 0.5")
    assert info.value.code == "-113"


@pytest.mark.parametrize(
    ("fault", "code"),
    [(Fault.TIMEOUT, "TIMEOUT"), (Fault.GARBAGE, "GARBLED"), (Fault.BUSY, "-200")],
)
async def test_faults_become_typed_errors(
    lamp: ThorlabsDC2200, lamp_sim: Dc2200Simulator, fault: Fault, code: str
) -> None:
    lamp_sim.faults.inject(fault, count=1)
    start = time.monotonic()
    with pytest.raises(LampError) as info:
        await lamp.set_current(0.5)
    assert time.monotonic() - start < TIMEOUT + 1.5  # margin for a loaded CI host
    assert info.value.code == code
    await lamp.safe_state()  # the lamp is still reachable and confirmed off
    assert not lamp_sim.output_on


async def test_over_temperature_switches_off_and_is_reported(
    lamp: ThorlabsDC2200, lamp_sim: Dc2200Simulator
) -> None:
    await lamp.set_current(0.5)
    await lamp.set_output(True)
    lamp_sim.faults.inject(Fault.OVERLOAD)
    with pytest.raises(LampError) as info:
        await lamp.set_output(True)
    assert info.value.code == "-300"
    status = await lamp.status()
    assert status.head_over_temperature and not status.output_on
    await lamp.safe_state()


async def test_disconnect_is_typed_in_process(lamp_sim: Dc2200Simulator) -> None:
    driver = ThorlabsDC2200(InProcessTransport(lamp_sim, "lamp"), timeout=TIMEOUT)
    await driver.open()
    lamp_sim.faults.inject(Fault.DISCONNECT, count=1)
    with pytest.raises(LampError) as info:
        await driver.set_output(True)
    assert info.value.is_disconnected or info.value.is_timeout
    assert not lamp_sim.output_on
    await driver.reconnect()  # open() again: identified and confirmed off
    await driver.set_current(0.2)
    await driver.close()


async def test_context_manager_leaves_the_lamp_off(lamp_sim: Dc2200Simulator) -> None:
    with pytest.raises(RuntimeError):
        async with ThorlabsDC2200(InProcessTransport(lamp_sim), timeout=TIMEOUT) as driver:
            await driver.set_current(0.5)
            await driver.set_output(True)
            assert lamp_sim.output_on
            raise RuntimeError("protocol aborted")
    assert not lamp_sim.output_on


async def test_radiometer_sees_the_lamp(lamp_sim: Dc2200Simulator, clock: VirtualClock) -> None:
    meter_sim = Pm100Simulator(lamp_sim, seed=3)
    server = await serve_socket(meter_sim)
    meter = ThorlabsPM100(
        SerialTransport(server.url, "radiometer"), sensor_area=0.709, timeout=TIMEOUT
    )
    lamp = ThorlabsDC2200(InProcessTransport(lamp_sim), timeout=TIMEOUT)
    try:
        await meter.open()
        await lamp.open()
        assert (await meter.read()).irradiance == pytest.approx(0.0, abs=0.01)
        await lamp.set_current(0.7)
        await lamp.set_output(True)
        reading = await meter.read()
        assert reading.irradiance == pytest.approx(20.0, rel=0.02)
        assert meter_sim.wavelength == 405.0 and meter_sim.auto_range
        meter_sim.wavelength = 633.0  # someone changed it at the front panel
        assert (await meter.read()).irradiance < 15.0
        meter_sim.faults.inject(Fault.TIMEOUT, count=1)
        with pytest.raises(RadiometerError) as info:
            await meter.read()
        assert info.value.is_timeout
    finally:
        await lamp.close()
        await meter.close()
        await server.close()


@pytest.mark.slow
async def test_visa_transport_over_a_tcpip_socket_resource(lamp_sim: Dc2200Simulator) -> None:
    """The VISA path (pyvisa-py) against the simulator on a loopback SOCKET resource."""
    server = await serve_socket(lamp_sim)
    resource = f"TCPIP::127.0.0.1::{server.port}::SOCKET"
    driver = ThorlabsDC2200(VisaTransport(resource, "lamp"), timeout=1.0)
    try:
        await driver.open()
        await driver.set_current(0.3)
        await driver.set_output(True)
        assert lamp_sim.output_on
        await driver.safe_state()
        assert not lamp_sim.output_on
    finally:
        await driver.close()
        await server.close()
