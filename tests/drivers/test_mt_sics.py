"""MT-SICS driver: scripted byte exchanges for every command, error mapping, parser fuzzing."""

from __future__ import annotations

import asyncio

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmt_lab.drivers.errors import BalanceError, TransportDisconnectedError
from pmt_lab.drivers.mt_sics import (
    MettlerToledoBalance,
    parse_commands,
    parse_reply,
    parse_weight,
    tokenize,
)
from pmt_lab.drivers.transport import ScriptedTransport, Step
from tests.drivers.scripted import scripted

I0 = (
    b"I0\r\n",
    b'I0 B 0 "I0"\r\nI0 B 0 "I2"\r\nI0 B 0 "I3"\r\nI0 B 0 "I4"\r\nI0 B 0 "S"\r\n'
    b'I0 B 0 "SI"\r\nI0 B 0 "SIR"\r\nI0 B 0 "Z"\r\nI0 B 0 "@"\r\nI0 B 1 "T"\r\n'
    b'I0 B 1 "TI"\r\nI0 B 1 "ZI"\r\nI0 B 1 "TA"\r\nI0 A 1 "TAC"\r\n',
)
IDENTIFY: list[Step] = [
    I0,
    (b"I2\r\n", b'I2 A "WXS205SDU WXA-Bridge 220.00900 g"\r\n'),
    (b"I3\r\n", b'I3 A "1.10 18.6.4.1361.772"\r\n'),
    (b"I4\r\n", b'I4 A "B207696838"\r\n'),
]


async def run_script(script: list[Step], body) -> MettlerToledoBalance:
    async with scripted(MettlerToledoBalance, [*IDENTIFY, *script], timeout=0.5) as balance:
        await body(balance)
    return balance


async def test_open_discovers_commands_and_identity() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        assert balance.info is not None
        assert balance.info.model == "WXS205SDU WXA-Bridge"
        assert balance.info.capacity == pytest.approx(220.009)
        assert balance.info.serial_number == "B207696838"
        assert balance.info.firmware == "1.10 18.6.4.1361.772"
        assert balance.commands is not None and balance.commands["T"] == 1

    await run_script([], body)


async def test_stable_weight_s() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        reading = await balance.weigh()
        assert reading.mass == pytest.approx(100.0)
        assert reading.stable and reading.unit == "g"
        assert reading.raw == "S S    100.0000 g"

    await run_script([(b"S\r\n", b"S S    100.0000 g\r\n")], body)


async def test_immediate_weight_is_dynamic_with_id_s() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        reading = await balance.weigh_immediately()
        assert reading.mass == pytest.approx(1.234)
        assert not reading.stable

    await run_script([(b"SI\r\n", b"S D      1.2340 g\r\n")], body)


async def test_milligram_and_kilogram_units_convert_to_gram() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        assert (await balance.weigh_immediately()).mass == pytest.approx(0.5)
        assert (await balance.weigh_immediately()).mass == pytest.approx(1500.0)

    await run_script(
        [(b"SI\r\n", b"S S 500.0 mg\r\n"), (b"SI\r\n", b"S S 1.5 kg\r\n")],
        body,
    )


async def test_zero_tare_and_clear() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        await balance.zero()
        await balance.zero(immediately=True)
        assert await balance.tare() == pytest.approx(2.486)
        assert await balance.tare(immediately=True) == pytest.approx(0.1)
        assert await balance.tare_weight() == pytest.approx(2.486)
        await balance.clear_tare()

    await run_script(
        [
            (b"Z\r\n", b"Z A\r\n"),
            (b"ZI\r\n", b"ZI D\r\n"),
            (b"T\r\n", b"T S      2.4860 g\r\n"),
            (b"TI\r\n", b"TI D 0.1000 g\r\n"),
            (b"TA\r\n", b"TA A      2.4860 g\r\n"),
            (b"TAC\r\n", b"TAC A\r\n"),
        ],
        body,
    )


async def test_tare_accepts_status_a() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        assert await balance.tare() == pytest.approx(2.486)

    await run_script([(b"T\r\n", b"T A 2.486 g\r\n")], body)


async def test_reset_answers_i4() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        assert await balance.reset() == "B207696838"

    await run_script([(b"@\r\n", b'I4 A "B207696838"\r\n')], body)


def test_both_balance_drivers_satisfy_the_balance_interface() -> None:
    from pmt_lab.drivers.balance import Balance
    from pmt_lab.drivers.sartorius import SartoriusBalance

    drivers: list[Balance] = [
        MettlerToledoBalance(ScriptedTransport([])),
        SartoriusBalance(ScriptedTransport([])),
    ]
    assert len(drivers) == 2


async def test_levels_i1() -> None:
    transport = ScriptedTransport([(b"I1\r\n", b'I1 A "01" "2.00" "2.20" "1.00" "1.50"\r\n')])
    balance = MettlerToledoBalance(transport)
    await transport.open()
    assert await balance.levels() == "01"
    transport.assert_consumed()


async def test_stream_sir_until_consumer_stops() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        readings = []
        stream = balance.stream()
        async for reading in stream:
            readings.append(reading)
            if len(readings) == 2:
                break
        await stream.aclose()
        assert [r.stable for r in readings] == [False, True]

    await run_script(
        [
            (b"SIR\r\n", b"S D 1.0000 g\r\nS S 1.0001 g\r\n"),
            (b"@\r\n", b'S S 1.0001 g\r\nI4 A "B207696838"\r\n'),
        ],
        body,
    )


@pytest.mark.parametrize(
    ("command", "reply", "code"),
    [
        ("S", b"S I\r\n", "S I"),
        ("S", b"S +\r\n", "S +"),
        ("S", b"S -\r\n", "S -"),
        ("S", b"ES\r\n", "ES"),
        ("S", b"ET\r\n", "ET"),
        ("S", b"EL\r\n", "EL"),
        ("S", b"S S Error 10b\r\n", "Error 10b"),
        ("S", b"S S 1.0 ct\r\n", "UNIT"),
        ("S", b"S S abc g\r\n", "GARBLED"),
        ("S", b"Z A\r\n", "GARBLED"),
        ("S", b"\xff\xfe\r\n", "GARBLED"),
        ("Z", b"Z I\r\n", "Z I"),
        ("Z", b"Z +\r\n", "Z +"),
        ("T", b"T -\r\n", "T -"),
        ("T", b"T L\r\n", "T L"),
    ],
)
async def test_error_replies_map_to_typed_errors(command: str, reply: bytes, code: str) -> None:
    calls = {"S": lambda b: b.weigh(), "Z": lambda b: b.zero(), "T": lambda b: b.tare()}

    async def body(balance: MettlerToledoBalance) -> None:
        with pytest.raises(BalanceError) as info:
            await calls[command](balance)
        assert info.value.code == code
        assert info.value.device == "balance"

    await run_script([(f"{command}\r\n".encode(), reply)], body)


async def test_no_reply_is_a_timeout_and_stale_input_is_dropped_next_time() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        with pytest.raises(BalanceError) as info:
            await balance.weigh_immediately()
        assert info.value.is_timeout
        assert (await balance.weigh_immediately()).mass == pytest.approx(2.0)

    await run_script([(b"SI\r\n", b""), (b"SI\r\n", b"S S 2.0 g\r\n")], body)


async def test_disconnect_is_typed() -> None:
    async def body(balance: MettlerToledoBalance) -> None:
        with pytest.raises(BalanceError) as info:
            await balance.weigh()
        assert info.value.is_disconnected

    await run_script([(b"S\r\n", TransportDisconnectedError("cable pulled"))], body)


async def test_unlisted_command_is_refused_without_sending() -> None:
    transport = ScriptedTransport(
        [
            (b"I0\r\n", b'I0 B 0 "I2"\r\nI0 B 0 "I3"\r\nI0 A 0 "I4"\r\n'),
            *IDENTIFY[1:],
        ]
    )
    balance = MettlerToledoBalance(transport)
    await balance.open()
    with pytest.raises(BalanceError) as info:
        await balance.tare()
    assert info.value.code == "UNSUPPORTED"
    transport.assert_consumed()


async def test_commands_never_overlap() -> None:
    """Two concurrent callers: the second command is sent only after the first reply."""
    transport = ScriptedTransport([(b"SI\r\n", b"S S 1.0 g\r\n"), (b"SI\r\n", b"S S 2.0 g\r\n")])
    balance = MettlerToledoBalance(transport)
    await transport.open()
    first, second = await asyncio.gather(balance.weigh_immediately(), balance.weigh_immediately())
    assert (first.mass, second.mass) == (1.0, 2.0)
    transport.assert_consumed()


# ------------------------------------------------------------------ parsers


def test_tokenize_keeps_quoted_text() -> None:
    assert tokenize('I2 A "WXS205SDU WXA-Bridge 220.00900 g"') == [
        "I2",
        "A",
        "WXS205SDU WXA-Bridge 220.00900 g",
    ]
    assert tokenize('I1 A "01" "" ""') == ["I1", "A", "01", "", ""]


@pytest.mark.parametrize(
    "line", ['I2 A "open', "", "   ", "S", "s S 1 g", "S Q 1 g", 'S A x"y', "S\tS 1 g"]
)
def test_malformed_lines_are_garbled(line: str) -> None:
    with pytest.raises(BalanceError) as info:
        parse_reply(line)
    assert info.value.code == "GARBLED"


def test_parse_commands_rejects_bad_levels() -> None:
    with pytest.raises(BalanceError):
        parse_commands([parse_reply('I0 A x "S"')])


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=60))
def test_fuzz_parse_reply_raises_only_balance_errors(line: str) -> None:
    try:
        reply = parse_reply(line)
    except BalanceError:
        return
    try:
        parse_weight(reply)
    except BalanceError:
        pass


WEIGHT_ALPHABET = st.sampled_from(list('SDIAB+-0123456789.e gmkct"Error ') + ["inf", "nan"])


@settings(max_examples=300, deadline=None)
@given(st.lists(WEIGHT_ALPHABET, max_size=20).map("".join))
def test_fuzz_weight_like_lines(line: str) -> None:
    try:
        reading = parse_weight(parse_reply(line))
    except BalanceError:
        return
    assert reading.mass == reading.mass  # never NaN


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=40))
async def test_fuzz_driver_with_random_reply_bytes(reply: bytes) -> None:
    """Whatever the balance sends back, the driver raises a BalanceError or returns."""
    transport = ScriptedTransport([(b"SI\r\n", reply + b"\r\n")])
    balance = MettlerToledoBalance(transport, timeout=0.01)
    await transport.open()
    try:
        await balance.weigh_immediately()
    except BalanceError:
        pass


async def test_cancelled_weighing_is_cancelled_on_the_balance_before_the_next_command() -> None:
    transport = ScriptedTransport(
        [
            (b"I0\r\n", b'I0 B 0 "S"\r\nI0 B 0 "SI"\r\nI0 B 1 "C"\r\nI0 B 0 "I2"\r\n'
             b'I0 B 0 "I3"\r\nI0 A 0 "I4"\r\n'),
            *IDENTIFY[1:],
            (b"S\r\n", b""),  # the operator aborts while the balance is settling
            (b"C\r\n", b"S I\r\nC B\r\nC A\r\n"),
            (b"SI\r\n", b"S D 1.0 g\r\n"),
        ]
    )  # fmt: skip
    balance = MettlerToledoBalance(transport, timeout=5.0, stable_timeout=5.0)
    await balance.open()

    reading = asyncio.Event()

    async def never(terminator: bytes, timeout: float) -> bytes:  # noqa: ASYNC109
        reading.set()
        await asyncio.Event().wait()  # the balance is still settling when it is cancelled
        return b""

    original = transport.read_until
    transport.read_until = never  # type: ignore[method-assign]
    task = asyncio.create_task(balance.weigh())
    await reading.wait()  # cancel while the driver waits for the reply, not before it sent
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    transport.read_until = original  # type: ignore[method-assign]
    assert (await balance.weigh_immediately()).mass == 1.0
    transport.assert_consumed()


async def test_endless_multiline_reply_is_cut_off() -> None:
    transport = ScriptedTransport([(b"I0\r\n", b'I0 B 0 "S"\r\n' * 1500)])
    balance = MettlerToledoBalance(transport)
    await transport.open()
    with pytest.raises(BalanceError) as info:
        await balance.supported_commands()
    assert info.value.code == "GARBLED"


async def test_busy_multiline_reply_just_inside_the_timeout_is_bounded_by_a_deadline() -> None:
    """A balance that keeps sending ``I0 B`` lines just inside the read timeout: ``open()``
    gives up after a few read timeouts (virtual clock), not after MAX_LINES of them."""
    transport = ScriptedTransport([(b"I0\r\n", b'I0 B 0 "S"\r\n' * 900)])
    balance = MettlerToledoBalance(transport, timeout=1.0)
    now = [0.0]
    balance.clock = lambda: now[0]
    original = transport.read_until
    waits: list[float] = []

    async def slow(terminator: bytes, timeout: float) -> bytes:  # noqa: ASYNC109
        waits.append(timeout)
        now[0] += 0.9 * timeout  # each line arrives just inside the read timeout
        return await original(terminator, timeout)

    transport.read_until = slow  # type: ignore[method-assign]
    with pytest.raises(BalanceError) as info:
        await balance.open()
    assert info.value.is_timeout
    assert "kept sending" in str(info.value)
    assert now[0] <= 5.0  # a few read timeouts, not ~900
    assert max(waits) <= 1.0  # no single read waits longer than the read timeout


async def test_transport_error_while_cancelling_is_typed() -> None:
    """The cable is pulled while the driver sends ``C`` after an interruption: the caller
    gets a BalanceError (DISCONNECTED), never a raw transport error."""
    transport = ScriptedTransport(
        [
            (b"I0\r\n", b'I0 B 0 "S"\r\nI0 B 0 "SI"\r\nI0 B 1 "C"\r\nI0 B 0 "I2"\r\n'
             b'I0 B 0 "I3"\r\nI0 A 0 "I4"\r\n'),
            *IDENTIFY[1:],
            (b"SI\r\n", b""),  # no answer: a timeout, so the next command cancels first
        ]
    )  # fmt: skip
    balance = MettlerToledoBalance(transport, timeout=0.2)
    await balance.open()
    with pytest.raises(BalanceError) as info:
        await balance.weigh_immediately()
    assert info.value.is_timeout
    original = transport.write

    async def pulled(data: bytes) -> None:
        if data == b"C\r\n":
            raise TransportDisconnectedError("cable pulled", transport.name)
        await original(data)

    transport.write = pulled  # type: ignore[method-assign]
    with pytest.raises(BalanceError) as info:
        await balance.weigh_immediately()
    assert info.value.is_disconnected
