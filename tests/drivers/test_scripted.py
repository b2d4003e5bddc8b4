"""The ``scripted`` helper fails a test that leaves the transcript unplayed or strays from it."""

from __future__ import annotations

import pytest

from pmt_lab.drivers.caliper import MitutoyoCaliper
from pmt_lab.drivers.transport import ScriptMismatch
from tests.drivers.scripted import scripted

READING = (b"1\r", b"01A+00012.34\r")


async def test_a_played_transcript_passes_and_closes_the_driver() -> None:
    async with scripted(MitutoyoCaliper, [READING]) as caliper:
        assert await caliper.read() == pytest.approx(12.34)
    assert not caliper.transport.is_open


async def test_a_step_never_sent_fails() -> None:
    with pytest.raises(ScriptMismatch, match="1 steps never sent"):
        async with scripted(MitutoyoCaliper, [READING, READING]) as caliper:
            await caliper.read()


async def test_bytes_off_the_script_fail() -> None:
    with pytest.raises(ScriptMismatch, match="expected"):
        async with scripted(MitutoyoCaliper, [(b"2\r", b"01A+00012.34\r")]) as caliper:
            await caliper.read()
