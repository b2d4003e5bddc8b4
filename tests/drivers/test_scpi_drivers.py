"""DC2200 and PM100 drivers: scripted byte exchanges, error-queue mapping, parser fuzzing."""

from __future__ import annotations

from contextlib import AbstractAsyncContextManager

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmt_lab.drivers.dc2200 import ThorlabsDC2200
from pmt_lab.drivers.errors import DeviceError, LampError, RadiometerError
from pmt_lab.drivers.pm100 import ThorlabsPM100
from pmt_lab.drivers.scpi import parse_bool, parse_error, parse_float, parse_identity
from pmt_lab.drivers.transport import ScriptedTransport, Step
from tests.drivers.scripted import scripted

NO_ERROR = (b"SYST:ERR?\n", b'+0,"No error"\n')


def write(command: str, error: bytes | None = None) -> list[Step]:
    """A set command (no reply) and the error-queue check that follows it."""
    steps: list[Step] = [(command.encode() + b"\n", b"")]
    if error is not None:
        steps.append((b"SYST:ERR?\n", error + b"\n"))
    steps.append(NO_ERROR)
    return steps


def query(command: str, reply: str) -> list[Step]:
    return [(command.encode() + b"\n", reply.encode() + b"\n")]


LAMP_OPEN = [
    *query("*IDN?", "Thorlabs,DC2200,M00123456,1.0.4"),
    *write("*CLS"),
    *write("OUTPUT1:STATE OFF"),
    *query("OUTPUT1:STATE?", "0"),
]


def lamp_with(
    script: list[Step], max_current: float = 1.0
) -> AbstractAsyncContextManager[ThorlabsDC2200]:
    """An opened DC2200 over ``script`` (after the opening exchange), consumed exactly."""
    return scripted(ThorlabsDC2200, [*LAMP_OPEN, *script], timeout=0.1, max_current=max_current)


async def test_lamp_open_identifies_and_switches_off() -> None:
    async with lamp_with([]) as lamp:
        assert lamp.identity is not None and lamp.identity.serial_number == "M00123456"


async def test_lamp_set_current_uses_thorlabs_headers_verbatim() -> None:
    async with lamp_with(
        [
            *query("SOURCE1:CURRENT:LIMIT?", "1.000000E+00"),
            *write("SOURCE1:MODE CC"),
            *write("SOURCE1:CCURENT:CURRENT 0.7000"),
            *query("SOURCE1:CCURENT:CURRENT?", "7.000000E-01"),
            *write("OUTPUT1:STATE ON"),
            *query("OUTPUT1:STATE?", "1"),
            *query("SENSE3:CURRENT:DATA?", "6.999000E-01"),
        ]
    ) as lamp:
        await lamp.set_current(0.7)
        await lamp.set_output(True)
        assert await lamp.measured_current() == pytest.approx(0.6999)


async def test_lamp_brightness_and_status() -> None:
    async with lamp_with(
        [
            *write("SOURCE1:MODE CB"),
            *write("SOURCE1:CBRIGHTNESS:BRIGHTNESS 50.00"),
            *query("OUTPUT1:STATE?", "0"),
            *query("SOURCE1:MODE?", "CB"),
            *query("SOURCE1:CCURENT:CURRENT?", "1.0E-01"),
            *query("SENSE3:CURRENT:DATA?", "0.0E+00"),
            *query("SOURCE1:CURRENT:LIMIT?", "1.0E+00"),
            *query("OUTPUT1:PROTECTION:INTLOCK:TRIPPED?", "0"),
            *query("OUTPUT1:PROTECTION:TEMPERATURE:HEAD:TRIPPED?", "0"),
        ]
    ) as lamp:
        await lamp.set_brightness(50.0)
        status = await lamp.status()
        assert status.mode == "CB" and not status.output_on and status.current_limit == 1.0


async def test_refused_command_raises_with_the_scpi_code() -> None:
    async with lamp_with([*write("SOURCE1:MODE CB", b'-224,"Illegal parameter value"')]) as lamp:
        with pytest.raises(LampError) as info:
            await lamp.set_brightness(10.0)
        assert info.value.code == "-224"


async def test_current_range_is_checked_before_sending() -> None:
    async with lamp_with([*query("SOURCE1:CURRENT:LIMIT?", "2.0E+00")], max_current=0.8) as lamp:
        with pytest.raises(LampError, match="at most 0.8 A") as info:
            await lamp.set_current(0.9)
        assert info.value.code == "RANGE"


async def test_output_read_back_mismatch_is_an_error() -> None:
    async with lamp_with([*write("OUTPUT1:STATE ON"), *query("OUTPUT1:STATE?", "0")]) as lamp:
        with pytest.raises(LampError) as info:
            await lamp.set_output(True)
        assert info.value.code == "READBACK"


async def test_safe_state_retries_then_reports() -> None:
    failing = [*write("OUTPUT1:STATE OFF"), *query("OUTPUT1:STATE?", "1")] * 3
    async with lamp_with(failing) as lamp:
        with pytest.raises(LampError) as info:
            await lamp.safe_state()
        assert info.value.code == "SAFE_STATE"


async def test_wrong_instrument_is_refused() -> None:
    transport = ScriptedTransport(query("*IDN?", "Thorlabs,PM100USB,P1,1.0"))
    with pytest.raises(LampError) as info:
        await ThorlabsDC2200(transport).open()
    assert info.value.code == "WRONG_DEVICE"


async def test_lamp_timeout_is_typed() -> None:
    transport = ScriptedTransport([(b"*IDN?\n", b"")])
    with pytest.raises(LampError) as info:
        await ThorlabsDC2200(transport, timeout=0.05).open()
    assert info.value.is_timeout


PM_OPEN = [
    *query("*IDN?", "Thorlabs,PM100USB,P2000001,1.7.0"),
    *write("*CLS"),
    *query("SYST:SENS:IDN?", "S120VC,123,01-Jan-2026,1,18,289"),
    *write("SENS:CORR:WAV 405"),
    *query("SENS:CORR:WAV?", "4.050000E+02"),
    *write("SENS:POW:UNIT W"),
    *write("SENS:POW:RANG:AUTO ON"),
]


async def test_radiometer_irradiance_over_the_aperture() -> None:
    steps = [*PM_OPEN, *query("MEAS:POW?", "1.418000E-01")]
    async with scripted(ThorlabsPM100, steps, sensor_area=0.709) as meter:
        assert meter.sensor == "S120VC"
        reading = await meter.read()
        assert reading.power == pytest.approx(0.1418)
        assert reading.irradiance == pytest.approx(200.0)


async def test_radiometer_wavelength_read_back() -> None:
    script = PM_OPEN[:6] + [*query("SENS:CORR:WAV?", "6.330000E+02")]
    transport = ScriptedTransport(script)
    with pytest.raises(RadiometerError) as info:
        await ThorlabsPM100(transport, sensor_area=0.709).open()
    assert info.value.code == "READBACK"


@pytest.mark.parametrize("reply", ["9.91E37", "abc", "", "1.0.0", "nan", "inf", "1e999"])
def test_bad_numbers_are_garbled(reply: str) -> None:
    with pytest.raises(LampError) as info:
        parse_float(reply, LampError)
    assert info.value.code == "GARBLED"


def test_parsers() -> None:
    assert parse_error('-113,"Undefined header"', LampError) == (-113, "Undefined header")
    assert parse_error('+0,"No error"', LampError) == (0, "No error")
    assert parse_bool("ON", LampError) and not parse_bool("0", LampError)
    assert parse_identity("A,B,C,D", LampError).model == "B"
    for bad in ("0", '1,"x', "x,y"):
        with pytest.raises(LampError):
            parse_error(bad, LampError)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_fuzz_scpi_parsers(reply: str) -> None:
    for parser in (parse_float, parse_bool, parse_error, parse_identity):
        try:
            parser(reply, LampError)
        except DeviceError:
            pass


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=30))
async def test_fuzz_lamp_with_random_reply_bytes(reply: bytes) -> None:
    transport = ScriptedTransport([(b"*IDN?\n", reply + b"\n")])
    try:
        await ThorlabsDC2200(transport, timeout=0.01).open()
    except LampError:
        pass


async def test_error_queue_is_drained() -> None:
    async with lamp_with(
        [
            (b"SYST:ERR?\n", b'-113,"Undefined header"\n'),
            (b"SYST:ERR?\n", b'-224,"Illegal parameter value"\n'),
            NO_ERROR,
        ]
    ) as lamp:
        assert await lamp.errors() == [
            (-113, "Undefined header"),
            (-224, "Illegal parameter value"),
        ]


async def test_radiometer_power_and_implausible_values() -> None:
    steps = [*PM_OPEN, *query("MEAS:POW?", "1.0E-03"), *query("MEAS:POW?", "5.0E+01")]
    async with scripted(ThorlabsPM100, steps, sensor_area=1.0) as meter:
        assert await meter.power() == pytest.approx(0.001)
        with pytest.raises(RadiometerError) as info:
            await meter.power()
        assert info.value.code == "GARBLED"


async def test_late_reply_after_a_timeout_is_skipped_by_resynchronising() -> None:
    async with lamp_with(
        [
            (b"SENSE3:CURRENT:DATA?\n", b""),  # the reply comes too late…
            (b"*IDN?\n", b"6.999E-01\nThorlabs,DC2200,M00123456,1.0.4\n"),  # …and is skipped
            *query("OUTPUT1:STATE?", "0"),
        ]
    ) as lamp:
        with pytest.raises(LampError) as info:
            await lamp.measured_current()
        assert info.value.is_timeout
        assert await lamp.is_on() is False
