"""The base of the drivers that speak text lines over one transport.

A :class:`LineDevice` owns its :class:`~pmt_lab.drivers.transport.LineChannel` and the life
of its transport (open, :meth:`~LineDevice.reconnect`, :meth:`~LineDevice.close`), and
translates every failure below it into the device's own error type with
:meth:`~LineDevice.translated`: a lost cable surfaces as ``BalanceError`` code
``DISCONNECTED``, never as a bare transport error. A subclass sets :attr:`error_type` and
implements :meth:`open` (calling :meth:`open_channel` first) and :meth:`safe_state`.
Never imports a simulator.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import ClassVar

from pmt_lab.drivers.device import AsyncDevice
from pmt_lab.drivers.errors import GARBLED, DeviceError, TransportError, translated
from pmt_lab.drivers.transport import Framing, LineChannel, Transport

logger = logging.getLogger(__name__)


class LineDevice(AsyncDevice):
    """A driver over one line channel.

    Parameters
    ----------
    transport
        The byte channel to the instrument.
    framing
        The protocol's terminator and encoding.
    name
        Device label for logs and errors.
    timeout
        Default read timeout in s.
    """

    error_type: ClassVar[type[DeviceError]] = DeviceError
    """The exception type every failure of this device is raised as."""

    def __init__(self, transport: Transport, framing: Framing, name: str, timeout: float) -> None:
        self.name = name
        self.channel = LineChannel(transport, framing, timeout)

    @property
    def transport(self) -> Transport:
        """The byte channel under :attr:`channel`."""
        return self.channel.transport

    def translated(
        self, on_reply_error: Callable[[DeviceError], None] | None = None
    ) -> AbstractContextManager[None]:
        """A block whose transport and parser errors are raised as :attr:`error_type` named
        after this device (see :func:`~pmt_lab.drivers.errors.translated`)."""
        return translated(self.error_type, self.name, on_reply_error)

    def stale_if_garbled(self, exc: DeviceError) -> None:
        """A reply hook for :meth:`translated`: after a garbled reply, drop pending input
        before the next command (the rest of that reply may still arrive)."""
        if exc.code == GARBLED:
            self.channel.mark_stale()

    async def open_channel(self) -> None:
        """Open the transport and drop whatever input was waiting (stale replies)."""
        with self.translated():
            await self.transport.open()
            await self.transport.discard_input()

    async def reconnect(self) -> None:
        """Reopen a lost connection and run :meth:`open` again."""
        with self.translated():
            await self.transport.reconnect()
        await self.open()

    async def close(self) -> None:
        """Close the transport (call :meth:`safe_state` first; the context manager does)."""
        await self.transport.close()

    async def drop_input(self, what: str) -> None:
        """Drop pending input; an unreachable device is logged, never raised (the safe state
        of a device with nothing to switch off). ``what`` names it in the log line."""
        try:
            await self.transport.discard_input()
        except TransportError:
            logger.warning("[%s] safe state: %s not reachable", self.name, what)
