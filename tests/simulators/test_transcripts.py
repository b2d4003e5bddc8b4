"""Record a session, replay it against the driver (exactly) and against the simulator."""

from __future__ import annotations

from pathlib import Path

import pytest

from pmt_lab.clock import VirtualClock
from pmt_lab.drivers.mt_sics import MettlerToledoBalance, parse_reply
from pmt_lab.drivers.transcript import RecordingTransport, load_script
from pmt_lab.drivers.transport import ScriptedTransport
from pmt_lab.simulators.balance import BalanceSimulator
from pmt_lab.simulators.server import InProcessTransport


async def session(balance: MettlerToledoBalance) -> list[float]:
    await balance.open()
    try:
        values = [(await balance.weigh()).mass, await balance.tare()]
        await balance.zero()
        values.append((await balance.weigh_immediately()).mass)
        return values
    finally:
        await balance.close()


async def test_recorded_session_replays_exactly(tmp_path: Path) -> None:
    clock = VirtualClock()
    sim = BalanceSimulator(clock, seed=5)
    sim.place(2.5)
    path = tmp_path / "balance.jsonl"
    recorded = await session(
        MettlerToledoBalance(RecordingTransport(InProcessTransport(sim), path), timeout=0.5)
    )
    script = load_script(path)
    first_sent, first_reply = script[0]
    assert first_sent == b"I0\r\n"
    assert isinstance(first_reply, bytes) and first_reply.startswith(b"I0 B")
    replay = ScriptedTransport(script)
    assert await session(MettlerToledoBalance(replay, timeout=0.5)) == recorded
    replay.assert_consumed()


async def test_simulator_answers_a_transcript_with_the_same_reply_shapes(tmp_path: Path) -> None:
    """A transcript (here synthetic, in the lab: captured on the real balance) replayed
    against the simulator: every reply must have the same ID and status."""
    captured = [
        (b"I4\r\n", b'I4 A "B207696838"\r\n'),
        (b"SI\r\n", b"S D      1.2340 g\r\n"),
        (b"S\r\n", b"S S      1.2341 g\r\n"),
        (b"Z\r\n", b"Z A\r\n"),
        (b"T\r\n", b"T S      0.0000 g\r\n"),
        (b"@\r\n", b'I4 A "B207696838"\r\n'),
        (b"XYZ\r\n", b"ES\r\n"),
    ]
    sim = BalanceSimulator(VirtualClock())
    sim.place(1.234)
    transport = InProcessTransport(sim)
    await transport.open()
    try:
        for sent, expected in captured:
            await transport.write(sent)
            got = await transport.read_until(b"\r\n", 1.0)
            want_tokens = expected.decode().split()[:2]
            got_tokens = got.decode().split()[:2]
            if sent == b"SI\r\n":  # stability depends on timing; the ID must match
                assert got_tokens[0] == want_tokens[0]
            else:
                assert got_tokens == want_tokens, (sent, got)
            if want_tokens[0] not in ("ES",):
                parse_reply(got.decode().rstrip("\r\n"))
    finally:
        await transport.close()


def test_load_script_rejects_junk(tmp_path: Path) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"received": "41"}\n')
    with pytest.raises(ValueError, match="before anything was sent"):
        load_script(bad)
    bad.write_text("not json\n")
    with pytest.raises(ValueError, match="not a transcript line"):
        load_script(bad)
