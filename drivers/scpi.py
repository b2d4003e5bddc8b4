"""SCPI over any transport: newline-framed messages, the error queue, reply parsers.

Set commands have no reply in SCPI, so a driver learns of a refused command only from the
error queue (``SYST:ERR?`` → ``<code>,"<message>"``, ``0,"No error"`` when empty). The
short forms of headers are used where the instrument's own spelling is not known to work
verbatim: an SCPI parser must accept the short form of every node. Reply parsers raise a
device error with code ``GARBLED`` on anything malformed — never another exception.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
from contextlib import AbstractContextManager
from dataclasses import dataclass

from pmt_lab.drivers.errors import GARBLED, DeviceError, TransportTimeoutError, translated
from pmt_lab.drivers.transport import NEWLINE, LineChannel, Transport

logger = logging.getLogger(__name__)

SCPI_NOT_A_NUMBER = 9.91e37
"""SCPI's "not a number" reply value; treated as garbled."""

_ERROR = re.compile(r'^\s*([+-]?\d{1,6})\s*,\s*"(.*)"\s*$')
_NUMBER = re.compile(r"^\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d{1,3})?\s*$")
MAX_ERRORS = 32
"""Error-queue entries drained at most in one go (an instrument's queue is finite)."""


@dataclass(frozen=True)
class Identity:
    """``*IDN?`` fields."""

    manufacturer: str
    model: str
    serial_number: str
    firmware: str


def parse_error(reply: str, error_type: type[DeviceError]) -> tuple[int, str]:
    """Parse a ``SYST:ERR?`` reply into ``(code, message)``."""
    match = _ERROR.match(reply)
    if match is None:
        raise error_type(f"garbled error-queue reply {reply[:80]!r}", GARBLED)
    return int(match.group(1)), match.group(2)


def parse_float(reply: str, error_type: type[DeviceError]) -> float:
    """Parse a numeric reply (``+1.234E-03``)."""
    if _NUMBER.match(reply) is None:
        raise error_type(f"garbled numeric reply {reply[:80]!r}", GARBLED)
    value = float(reply)
    if not math.isfinite(value) or abs(value) >= SCPI_NOT_A_NUMBER:
        raise error_type(f"instrument returned no valid number ({reply.strip()})", GARBLED)
    return value


def parse_bool(reply: str, error_type: type[DeviceError]) -> bool:
    """Parse a boolean reply (``1``/``0``/``ON``/``OFF``)."""
    text = reply.strip().upper()
    if text in ("1", "ON"):
        return True
    if text in ("0", "OFF"):
        return False
    raise error_type(f"garbled boolean reply {reply[:80]!r}", GARBLED)


def parse_identity(reply: str, error_type: type[DeviceError]) -> Identity:
    """Parse ``*IDN?`` (four comma-separated fields)."""
    parts = [p.strip() for p in reply.split(",")]
    if len(parts) != 4 or not parts[1] or any(not p.isprintable() for p in parts):
        raise error_type(f"garbled *IDN? reply {reply[:80]!r}", GARBLED)
    return Identity(*parts)


class ScpiDevice:
    """Shared plumbing of SCPI drivers.

    Parameters
    ----------
    transport
        Byte channel (USBTMC through :class:`~pmt_lab.drivers.transport.VisaTransport`, or a
        serial/socket transport for SCPI over a line), or the owning driver's newline-framed
        :class:`~pmt_lab.drivers.transport.LineChannel`.
    error_type
        The device's exception type.
    name
        Device label.
    timeout
        Read timeout in s.
    """

    def __init__(
        self,
        transport: Transport | LineChannel,
        error_type: type[DeviceError],
        name: str,
        timeout: float = 2.0,
    ) -> None:
        if isinstance(transport, LineChannel):
            self.channel = transport
        else:
            self.channel = LineChannel(transport, NEWLINE, timeout)
        self.error_type = error_type
        self.name = name
        # One operation (a set command and its error check, or a query) at a time.
        self._operation = asyncio.Lock()
        self._resync = False

    def _desync(self, _: DeviceError | None = None) -> None:
        """A reply timed out or was garbled: a late or partial reply may still arrive."""
        self.channel.mark_stale()
        self._resync = True

    def translated(self, *, garbled: bool = False) -> AbstractContextManager[None]:
        """A block whose errors are raised as :attr:`error_type` named :attr:`name`; with
        ``garbled``, a reply parser's error also desynchronises (see :meth:`_desync`)."""
        return translated(self.error_type, self.name, self._desync if garbled else None)

    async def _ensure_synced(self) -> None:
        """After a lost reply, query ``*IDN?`` and skip lines until its 4-field answer, so a
        late reply to an earlier query is never taken for the next one's."""
        if not self._resync:
            return
        with self.translated():
            await self.channel.send("*IDN?")
            for _ in range(8):
                if (await self.channel.receive()).count(",") == 3:
                    self._resync = False
                    return
        raise self.error_type("cannot resynchronise with the instrument", GARBLED, self.name)

    async def query(self, command: str) -> str:
        """Send a query and return its reply line."""
        async with self._operation:
            return await self._query(command)

    async def _query(self, command: str) -> str:
        await self._ensure_synced()
        with self.translated():
            try:
                return await self.channel.query(command)
            except TransportTimeoutError:
                self._desync()
                raise

    async def query_float(self, command: str) -> float:
        """Query a number."""
        reply = await self.query(command)
        with self.translated(garbled=True):
            return parse_float(reply, self.error_type)

    async def query_bool(self, command: str) -> bool:
        """Query a boolean."""
        reply = await self.query(command)
        with self.translated(garbled=True):
            return parse_bool(reply, self.error_type)

    async def write(self, command: str) -> None:
        """Send a set command and raise the first error it left in the queue."""
        async with self._operation:
            await self._ensure_synced()
            with self.translated():
                await self.channel.write(command)
            await self._check_errors(command)

    async def errors(self) -> list[tuple[int, str]]:
        """Drain the error queue; return every ``(code, message)`` found."""
        async with self._operation:
            return await self._errors()

    async def _errors(self) -> list[tuple[int, str]]:
        found = []
        for _ in range(MAX_ERRORS):
            reply = await self._query("SYST:ERR?")
            with self.translated(garbled=True):
                code, message = parse_error(reply, self.error_type)
            if code == 0:
                break
            found.append((code, message))
        return found

    async def check_errors(self, after: str) -> None:
        """Raise the device error for the first queued error (``after`` names the command)."""
        async with self._operation:
            await self._check_errors(after)

    async def _check_errors(self, after: str) -> None:
        queued = await self._errors()
        if queued:
            code, message = queued[0]
            logger.warning("[%s] %s -> %d %s", self.name, after, code, message)
            raise self.error_type(f"{after}: {message}", str(code), self.name)

    async def identify(self) -> Identity:
        """``*IDN?``."""
        reply = await self.query("*IDN?")
        with self.translated(garbled=True):
            return parse_identity(reply, self.error_type)
