"""Sartorius SBI behind the Balance interface: scripted exchanges and parser fuzzing."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmt_lab.drivers.balance import Balance
from pmt_lab.drivers.errors import BalanceError
from pmt_lab.drivers.sartorius import SartoriusBalance, parse_sbi_reading
from pmt_lab.drivers.transport import ScriptedTransport, Step
from tests.drivers.scripted import scripted

OPEN: list[Step] = [
    (b"\x1bx1_\r\n", b"BCE224I-1S\r\n"),
    (b"\x1bx2_\r\n", b"0034567890\r\n"),
    (b"\x1bx3_\r\n", b"00-40-12\r\n"),
]


async def test_open_weigh_zero_tare() -> None:
    steps = [
        *OPEN,
        (b"\x1bP\r\n", b"N     +    0.0062    \r\n"),  # moving: unit blank
        (b"\x1bP\r\n", b"N     +    0.0061 g  \r\n"),
        (b"\x1bV\r\n", b""),
        (b"\x1bU\r\n", b""),
        (b"\x1bP\r\n", b"-    1.2345 g  \r\n"),
    ]
    async with scripted(SartoriusBalance, steps, poll_interval=0.0) as sartorius:
        balance: Balance = sartorius
        reading = await balance.weigh()
        assert reading.stable and reading.mass == pytest.approx(0.0061)
        await balance.zero()
        await balance.tare()
        assert (await balance.weigh_immediately()).mass == pytest.approx(-1.2345)


@pytest.mark.parametrize(
    ("line", "code"),
    [
        ("High", "SBI HIGH"),
        ("N     ERR 55", "SBI HIGH"),
        ("Low", "SBI LOW"),
        ("Stat", "SBI STAT"),
        ("+ 1.0 lb", "UNIT"),
        ("x", "GARBLED"),
        ("+ 1.0.0 g", "GARBLED"),
    ],
)
def test_error_lines(line: str, code: str) -> None:
    with pytest.raises(BalanceError) as info:
        parse_sbi_reading(line)
    assert info.value.code == code


async def test_never_stable_times_out() -> None:
    transport = ScriptedTransport([*OPEN, *[(b"\x1bP\r\n", b"+    1.0000    \r\n")] * 3])
    balance = SartoriusBalance(transport, stable_timeout=0.05, poll_interval=0.02)
    await balance.open()
    with pytest.raises(BalanceError) as info:
        await balance.weigh()
    assert info.value.code == "SBI UNSTABLE"


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=30))
def test_fuzz_sbi_parser(line: str) -> None:
    try:
        parse_sbi_reading(line)
    except BalanceError:
        pass


async def test_stream_polls_print() -> None:
    steps = [*OPEN, (b"\x1bP\r\n", b"+    1.0000 g  \r\n"), (b"\x1bP\r\n", b"+    1.0001 g  \r\n")]
    async with scripted(SartoriusBalance, steps, poll_interval=0.0) as balance:
        readings = []
        stream = balance.stream()
        async for reading in stream:
            readings.append(reading.mass)
            if len(readings) == 2:
                break
        await stream.aclose()
        assert readings == pytest.approx([1.0, 1.0001])
