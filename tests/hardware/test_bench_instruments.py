"""Tests a lab runs against its real instruments (``pytest -m hardware``).

Deselected by default. Each test reads where its instrument is from an environment
variable and is skipped when it is unset (the ``PMT_LAB_*`` names are cleared for every
test, so these use ``PMT_HW_*``):

- ``PMT_HW_BALANCE``: serial port of the MT-SICS balance (``/dev/ttyUSB0``);
  ``PMT_HW_BALANCE_BAUD`` (default 9600). The pan must be empty and closed.
- ``PMT_HW_LAMP``: VISA resource of the DC2200 (``USB0::0x1313::0x80C8::M00…::INSTR``).
  The LED is switched on at 50 mA for one second: cover it or point it away.
- ``PMT_HW_RADIOMETER``: VISA resource of the PM100; ``PMT_HW_SENSOR_AREA`` in cm².
- ``PMT_HW_CALIPER``: virtual COM port of the USB-ITN cable, or ``usb-itn``; press DATA
  when asked (the test waits up to 20 s).
- ``PMT_HW_USB_FOLDER``: a mounted stick; the calibration job is delivered to it.

See docs/devices.md.
"""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

import pytest

from pmt_lab.drivers.caliper import MitutoyoCaliper, UsbItnTransport
from pmt_lab.drivers.dc2200 import ThorlabsDC2200
from pmt_lab.drivers.mt_sics import MettlerToledoBalance
from pmt_lab.drivers.pm100 import ThorlabsPM100
from pmt_lab.drivers.printer.calibration import calibration_pattern
from pmt_lab.drivers.printer.delivery import deliver
from pmt_lab.drivers.printer.job import build_job
from pmt_lab.drivers.transport import SerialTransport, VisaTransport
from pmt_lab.printers import get_profile

pytestmark = pytest.mark.hardware


def _env(name: str) -> str:
    value = os.environ.get(name)
    if not value:
        pytest.skip(f"{name} is not set")
    return value


async def test_balance_identifies_and_weighs() -> None:
    baud = int(os.environ.get("PMT_HW_BALANCE_BAUD", "9600"))
    transport = SerialTransport(_env("PMT_HW_BALANCE"), "balance", baudrate=baud)
    async with MettlerToledoBalance(transport, timeout=3.0, stable_timeout=30.0) as balance:
        assert balance.commands is not None
        assert {"S", "SI", "Z", "@"} <= set(balance.commands)
        assert balance.info is not None and balance.info.serial_number
        assert (await balance.weigh_immediately()).unit == "g"
        await balance.zero()
        reading = await balance.weigh()
        assert reading.stable and abs(reading.mass) < 0.001


async def test_lamp_switches_and_reads_back() -> None:
    async with ThorlabsDC2200(VisaTransport(_env("PMT_HW_LAMP"), "lamp")) as lamp:
        assert not await lamp.is_on()
        await lamp.set_current(0.05)
        await lamp.set_output(True)
        await asyncio.sleep(1.0)
        assert await lamp.measured_current() == pytest.approx(0.05, rel=0.1)
        await lamp.safe_state()
        assert not await lamp.is_on()
        assert await lamp.errors() == []


async def test_radiometer_reads_power() -> None:
    area = float(os.environ.get("PMT_HW_SENSOR_AREA", "0.709"))
    transport = VisaTransport(_env("PMT_HW_RADIOMETER"), "radiometer")
    meter = ThorlabsPM100(transport, sensor_area=area)
    async with meter:
        assert meter.sensor
        reading = await meter.read()
        assert -0.01 < reading.power < 1.0


async def test_caliper_reads_a_length() -> None:
    url = _env("PMT_HW_CALIPER")
    transport = UsbItnTransport() if url == "usb-itn" else SerialTransport(url, "caliper")
    caliper = MitutoyoCaliper(transport, timeout=20.0)
    await caliper.open()
    try:
        assert 0.0 <= await caliper.read() < 300.0
    finally:
        await caliper.close()


def test_calibration_job_is_delivered_to_the_stick() -> None:
    folder = Path(_env("PMT_HW_USB_FOLDER"))
    profile = get_profile(os.environ.get("PMT_HW_PRINTER", "photon-mono-2"))
    job = build_job(profile, calibration_pattern(profile).design, 85.0, "pmt-calibration")
    receipt = deliver(job.data, folder, job.filename)
    assert receipt.sha256 == job.sha256
