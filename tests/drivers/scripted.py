"""``async with scripted(Driver, steps) as device``: a driver over a transcript that must be
consumed exactly (pymeasure's ``expected_protocol`` habit).

The driver is built on a :class:`~pmt_lab.drivers.transport.ScriptedTransport` and opened
(or, with ``opened=False``, only its transport is); when the block ends without an error the
driver is closed and the transcript must have been played to the last byte: a step never
sent or a reply never read fails the test, so a test cannot pass by doing less than it says.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable, Sequence
from contextlib import asynccontextmanager
from typing import Any, TypeVar

from pmt_lab.drivers.line import LineDevice
from pmt_lab.drivers.transport import ScriptedTransport, Step

D = TypeVar("D", bound=LineDevice)


@asynccontextmanager
async def scripted(
    driver: Callable[..., D], steps: Sequence[Step], *, opened: bool = True, **options: Any
) -> AsyncIterator[D]:
    """Yield ``driver(transport, **options)`` over ``steps``; assert them consumed on exit.

    Parameters
    ----------
    driver
        The driver class (or any callable taking the transport first).
    steps
        ``(sent, reply)`` pairs, terminators included.
    opened
        Run the driver's ``open()`` first (its exchanges belong in ``steps``); else only
        open the transport.
    options
        Keyword arguments for the driver.
    """
    transport = ScriptedTransport(steps)
    device = driver(transport, **options)
    if opened:
        await device.open()
    else:
        await transport.open()
    try:
        yield device
    finally:
        await device.close()
    transport.assert_consumed()
