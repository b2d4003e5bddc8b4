"""Caliper readout: scripted exchange, simulator, manual entry, USB-ITN vendor requests."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmt_lab.drivers.caliper import (
    ManualCaliper,
    MitutoyoCaliper,
    UsbItnTransport,
    parse_reading,
)
from pmt_lab.drivers.errors import CaliperError
from pmt_lab.drivers.transport import ScriptedTransport, SerialTransport
from pmt_lab.simulators.caliper import CaliperSimulator
from pmt_lab.simulators.faults import Fault
from pmt_lab.simulators.server import serve_pty
from tests.drivers.scripted import scripted


async def test_scripted_reading() -> None:
    steps = [(b"1\r", b"01A+00012.34\r"), (b"1\r", b"01A-00000.50\r")]
    async with scripted(MitutoyoCaliper, steps) as caliper:
        assert await caliper.read() == pytest.approx(12.34)
        assert (await caliper.measure("width")).value == pytest.approx(-0.5)


@pytest.mark.parametrize(
    ("reply", "code"),
    [("01B", "STATUS B"), ("01A", "GARBLED"), ("xyz", "GARBLED"), ("01A+99999999", "GARBLED")],
)
def test_bad_replies(reply: str, code: str) -> None:
    with pytest.raises(CaliperError) as info:
        parse_reading(reply)
    assert info.value.code == code


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=20))
def test_fuzz_parse_reading(reply: str) -> None:
    try:
        value = parse_reading(reply)
    except CaliperError:
        return
    assert abs(value) <= 2000


async def test_against_the_simulator_on_a_pty() -> None:
    sim = CaliperSimulator(34.3, seed=1)
    server = await serve_pty(sim)
    caliper = MitutoyoCaliper(SerialTransport(server.url, "caliper"), timeout=0.3)
    await caliper.open()
    try:
        readings = [await caliper.read() for _ in range(5)]
        assert all(abs(r - 34.3) < 0.06 for r in readings)
        sim.faults.inject(Fault.TIMEOUT, count=1)
        with pytest.raises(CaliperError) as info:
            await caliper.read()
        assert info.value.is_timeout
        sim.faults.inject(Fault.BUSY, count=1)
        with pytest.raises(CaliperError) as busy:
            await caliper.read()
        assert busy.value.code == "STATUS B"
        assert abs(await caliper.read() - 34.3) < 0.06
    finally:
        await caliper.close()
        await server.close()


async def test_manual_entry_retries_then_accepts() -> None:
    answers = iter(["abc", "-3", "20,3"])
    prompts: list[str] = []

    async def entry(prompt: str) -> str:
        prompts.append(prompt)
        return next(answers)

    reading = await ManualCaliper(entry).measure("Coupon width")
    assert reading.value == pytest.approx(20.3) and reading.source == "manual"
    assert "not a number" in prompts[1] and "outside" in prompts[2]


async def test_manual_entry_gives_up() -> None:
    async def entry(prompt: str) -> str:
        return "nope"

    with pytest.raises(CaliperError) as info:
        await ManualCaliper(entry, attempts=2).measure("x")
    assert info.value.code == "ENTRY"


class FakeEndpoint:
    bEndpointAddress = 0x81

    def __init__(self, device: FakeUsbItn) -> None:
        self.device = device

    def read(self, size: int, timeout: int) -> bytes:
        if not self.device.pending:
            raise TimeoutError("Operation timed out")
        return self.device.pending.pop(0)


class FakeUsbItn:
    """Records the vendor requests a USB-ITN cable would receive."""

    def __init__(self) -> None:
        self.requests: list[tuple[int, int, int, Any]] = []
        self.pending: list[bytes] = []

    def is_kernel_driver_active(self, interface: int) -> bool:
        return True

    def detach_kernel_driver(self, interface: int) -> None:
        self.requests.append((0, 0, 0, "detach"))

    def set_configuration(self, value: int) -> None:
        self.requests.append((0, 0, value, "config"))

    def ctrl_transfer(self, kind: int, request: int, value: int, index: int, data: Any) -> Any:
        self.requests.append((kind, request, value, data))
        if request == 0x03:
            self.pending.append(b"01A+00020.30\r")
        return b"\x00" if kind & 0x80 else None

    def get_active_configuration(self) -> dict[tuple[int, int], list[FakeEndpoint]]:
        return {(0, 0): [FakeEndpoint(self)]}


async def test_usb_itn_vendor_requests() -> None:
    device = FakeUsbItn()
    caliper = MitutoyoCaliper(UsbItnTransport(find=lambda **kw: device), timeout=0.2)
    await caliper.open()
    assert await caliper.read() == pytest.approx(20.3)
    assert (0x40, 0x01, 0xA5A5, None) in device.requests
    assert (0xC0, 0x02, 0, 1) in device.requests
    assert (0x40, 0x03, 0, b"1\r") in device.requests
    await caliper.close()


async def test_usb_itn_missing_cable() -> None:
    caliper = MitutoyoCaliper(UsbItnTransport(find=lambda **kw: None))
    with pytest.raises(CaliperError) as info:
        await caliper.open()
    assert info.value.is_disconnected


async def test_caliper_context_manager() -> None:
    transport = ScriptedTransport([(b"1\r", b"01A+00001.00\r")])
    async with MitutoyoCaliper(transport) as caliper:
        assert await caliper.read() == 1.0
    assert not transport.is_open
    transport.assert_consumed()
