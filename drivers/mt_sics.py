"""Mettler Toledo MT-SICS balances (level 0 and 1) over serial, pty or socket.

Wire facts (MT-SICS reference; research/hardware.md §3.1): ASCII, CR LF after every command
and reply, one command in flight (a second command sent before the first is answered may be
ignored or answered out of order). A reply is ``<ID> <status> [fields]`` where the ID echoes
the command — except ``SI`` (answers ``S``), ``@`` (answers ``I4``) and the whole-line errors
``ES`` (syntax), ``ET`` (transmission) and ``EL`` (logical). Status ``A`` done, ``B`` more
lines follow, ``S``/``D`` stable/dynamic weight, ``I`` not executable now (busy, or no
stable weight within the balance's stability timeout), ``L`` parameter not allowed, ``+``/``-``
overload/underload. ``I0`` is the authoritative command list.

This driver never writes settings (``M…`` commands persist across power cycles). Every
balance error becomes a :class:`~pmt_lab.drivers.errors.BalanceError` whose ``code`` is the
device's own (``ES``, ``S +``, ``Z I``, ``Error 10``…) or ``TIMEOUT``/``DISCONNECTED``/
``GARBLED``. Never imports a simulator.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import AsyncGenerator, Callable

from pmt_lab.drivers.balance import BalanceInfo, WeightReading
from pmt_lab.drivers.errors import GARBLED, TIMEOUT, BalanceError
from pmt_lab.drivers.line import LineDevice
from pmt_lab.drivers.transport import CRLF, Transport

logger = logging.getLogger(__name__)

MAX_LINES = 1000
"""Reply lines accepted for one command (``I0`` lists ~100); beyond, the line is garbage."""

REPLY_DEADLINE_TIMEOUTS = 4.0
"""A whole multi-line reply must arrive within this many read timeouts: a balance that keeps
sending ``B`` lines just inside the read timeout cannot hold the driver (``open()``'s ``I0``)
for :data:`MAX_LINES` timeouts. ~100 ``I0`` lines take ~1.6 s at 9600 baud."""

UNITS_TO_GRAM = {"g": 1.0, "mg": 1e-3, "kg": 1e3}
"""Units a weight reply may carry, with their factor to g; others are refused."""

WHOLE_LINE_ERRORS = {
    "ES": "syntax error: the balance did not recognise the command",
    "ET": "transmission error: parity, framing or break on the line",
    "EL": "logical error: the command cannot be executed",
}

STATUS_ERRORS = {
    "I": "command understood but not executable now (busy, or no stable weight within the "
    "balance's stability timeout)",
    "L": "parameter not allowed (logical error)",
    "+": "overload: the load exceeds the weighing range",
    "-": "underload: weighing pan missing or load below the zero range",
}

# Weigh-cell fault numbers (``S S Error <n>``) as documented for MT-SICS bridges.
CELL_FAULTS = {
    "1": "boot error",
    "2": "brand error",
    "3": "checksum error",
    "9": "option fail",
    "10": "EEPROM error",
    "11": "device mismatch",
    "12": "hot plug out",
    "14": "weight module / electronic mismatch",
    "15": "adjustment needed",
}


class SicsReply:
    """One parsed MT-SICS reply line.

    Attributes
    ----------
    ident
        Reply ID (``S``, ``I2``, ``Z``…).
    status
        Status token (``A``, ``B``, ``S``, ``D``, ``I``, ``L``, ``+``, ``-``).
    fields
        Remaining tokens, quotes removed.
    raw
        The line as received.
    """

    __slots__ = ("fields", "ident", "raw", "status")

    def __init__(self, ident: str, status: str, fields: tuple[str, ...], raw: str) -> None:
        self.ident = ident
        self.status = status
        self.fields = fields
        self.raw = raw

    def __repr__(self) -> str:
        return f"SicsReply({self.raw!r})"


def _garbled(line: str, why: str) -> BalanceError:
    return BalanceError(f"garbled reply {line[:80]!r}: {why}", GARBLED)


def tokenize(line: str) -> list[str]:
    """Split an MT-SICS line on spaces, keeping ``"quoted text"`` as one token.

    Raises
    ------
    BalanceError
        Code ``GARBLED``: control characters or an unterminated quote.
    """
    if any(ord(c) < 0x20 or ord(c) > 0x7E for c in line):
        raise _garbled(line, "non-printable characters")
    tokens: list[str] = []
    i, n = 0, len(line)
    while i < n:
        if line[i] == " ":
            i += 1
            continue
        if line[i] == '"':
            end = line.find('"', i + 1)
            if end < 0:
                raise _garbled(line, "unterminated quote")
            tokens.append(line[i + 1 : end])
            i = end + 1
            continue
        end = line.find(" ", i)
        end = n if end < 0 else end
        token = line[i:end]
        if '"' in token:
            raise _garbled(line, "quote inside a token")
        tokens.append(token)
        i = end
    return tokens


def parse_reply(line: str) -> SicsReply:
    """Parse one reply line (without CR LF).

    Raises
    ------
    BalanceError
        ``ES``/``ET``/``EL`` for whole-line errors, ``GARBLED`` for anything unparsable.
    """
    tokens = tokenize(line)
    if not tokens:
        raise _garbled(line, "empty line")
    ident = tokens[0]
    if len(tokens) == 1 and ident in WHOLE_LINE_ERRORS:
        raise BalanceError(WHOLE_LINE_ERRORS[ident], ident)
    if not (ident.isalnum() and ident.isascii() and ident[0].isalpha() and ident.isupper()):
        raise _garbled(line, f"bad reply ID {ident!r}")
    if len(tokens) < 2:
        raise _garbled(line, "no status")
    status = tokens[1]
    if status not in {"A", "B", "S", "D", "I", "L", "+", "-"}:
        raise _garbled(line, f"unknown status {status!r}")
    return SicsReply(ident, status, tuple(tokens[2:]), line)


def check_status(reply: SicsReply, ident: str) -> SicsReply:
    """Raise the balance's error if ``reply`` is not a success reply to ``ident``."""
    if reply.ident != ident:
        raise _garbled(reply.raw, f"expected a reply to {ident!r}")
    if reply.status in STATUS_ERRORS:
        raise BalanceError(f"{ident}: {STATUS_ERRORS[reply.status]}", f"{ident} {reply.status}")
    return reply


def parse_weight(reply: SicsReply) -> WeightReading:
    """Turn an ``S S``/``S D`` reply into a reading in g.

    Raises
    ------
    BalanceError
        ``S I``/``S +``/``S -``, a weigh-cell fault (``Error <n>``), a unit other than g, mg,
        kg, or an unparsable value (``GARBLED``).
    """
    check_status(reply, "S")
    if reply.status not in ("S", "D"):
        raise _garbled(reply.raw, f"status {reply.status!r} is not a weight")
    if reply.fields and reply.fields[0] == "Error":
        number = reply.fields[1] if len(reply.fields) > 1 else "?"
        digits = number.rstrip("btBT")
        what = CELL_FAULTS.get(digits, "unknown fault")
        source = "terminal" if number.endswith(("t", "T")) else "weigh cell"
        raise BalanceError(f"{source} reports {what}", f"Error {number}")
    if len(reply.fields) != 2:
        raise _garbled(reply.raw, "expected a value and a unit")
    text, unit = reply.fields
    try:
        value = float(text)
    except ValueError:
        raise _garbled(reply.raw, f"value {text!r} is not a number") from None
    if not math.isfinite(value) or any(c not in "+-.0123456789" for c in text):
        raise _garbled(reply.raw, f"value {text!r} is not a decimal number")
    if unit not in UNITS_TO_GRAM:
        raise BalanceError(f"reading in unit {unit!r}; set the balance's host unit to g", "UNIT")
    return WeightReading(value * UNITS_TO_GRAM[unit], reply.status == "S", unit, reply.raw)


def parse_commands(replies: list[SicsReply]) -> dict[str, int]:
    """Turn the ``I0`` lines (``I0 B <level> "<cmd>"`` … ``I0 A …``) into command → level."""
    commands: dict[str, int] = {}
    for reply in replies:
        check_status(reply, "I0")
        if len(reply.fields) != 2 or not reply.fields[0].isdecimal():
            raise _garbled(reply.raw, "expected a level and a command")
        commands[reply.fields[1]] = int(reply.fields[0])
    return commands


class MettlerToledoBalance(LineDevice):
    """An MT-SICS balance. Async; one command in flight; masses in g, times in s.

    Parameters
    ----------
    transport
        Byte channel to the balance (serial 9600 8N1 by default on real units).
    name
        Device label for logs and errors.
    timeout
        Read timeout for ordinary replies, in s.
    stable_timeout
        Read timeout for ``S`` (the balance waits for stability before answering), in s.

    Examples
    --------
    ``async with MettlerToledoBalance(SerialTransport("/dev/ttyUSB0")) as balance:``
    ``reading = await balance.weigh()``
    """

    error_type = BalanceError

    def __init__(
        self,
        transport: Transport,
        *,
        name: str = "balance",
        timeout: float = 2.0,
        stable_timeout: float = 30.0,
    ) -> None:
        super().__init__(transport, CRLF, name, timeout)
        self.timeout = timeout
        self.stable_timeout = stable_timeout
        self.commands: dict[str, int] | None = None
        """Commands the balance listed in ``I0`` (``None`` before :meth:`open`)."""
        self.info: BalanceInfo | None = None
        self._interrupted = False
        self.clock: Callable[[], float] = time.monotonic
        """Monotonic clock in s for the whole-reply deadline (replaceable in tests)."""

    # ---------------------------------------------------------------- connection

    async def open(self) -> None:
        """Open the transport, discard stale input, discover commands (``I0``) and identify."""
        await self.open_channel()
        self.commands = None
        self.commands = await self.supported_commands()
        self.info = await self.identify()
        logger.info(
            "[%s] %s S/N %s, firmware %s, %d commands",
            self.name,
            self.info.model,
            self.info.serial_number,
            self.info.firmware,
            len(self.commands),
        )

    async def safe_state(self) -> None:
        """Leave the balance idle: stop streaming, drop pending input. Never raises for a
        lost balance — there is nothing hazardous to switch off."""
        await self.drop_input("balance")

    # ---------------------------------------------------------------- exchanges

    def _require(self, command: str) -> None:
        if self.commands is not None and command not in self.commands:
            raise BalanceError(f"the balance does not list {command!r} in I0", "UNSUPPORTED")

    async def _receive(self, timeout: float) -> SicsReply:
        with self.translated(self.stale_if_garbled):
            return parse_reply(await self.channel.receive(timeout))

    async def exchange(self, command: str, timeout: float | None = None) -> list[SicsReply]:
        """Send ``command`` and return its reply lines (several when the status is ``B``)."""
        self._require(command.split(" ")[0])
        wait = self.timeout if timeout is None else timeout
        async with self.channel.lock:
            if self._interrupted:
                await self._cancel_pending()
            with self.translated():
                await self.channel.send(command)
            try:
                deadline = self.clock() + REPLY_DEADLINE_TIMEOUTS * wait
                replies = [await self._receive(wait)]
                while replies[-1].status == "B":
                    if len(replies) >= MAX_LINES:
                        self.channel.mark_stale()
                        raise BalanceError(
                            f"{command}: more than {MAX_LINES} reply lines", GARBLED, self.name
                        )
                    remaining = deadline - self.clock()
                    if remaining <= 0:
                        self.channel.mark_stale()
                        raise BalanceError(
                            f"{command}: the balance kept sending 'more lines follow' (B) for "
                            f"{REPLY_DEADLINE_TIMEOUTS * wait:g} s ({len(replies)} lines) "
                            "without ending the reply; is it busy or stuck?",
                            TIMEOUT,
                            self.name,
                        )
                    replies.append(await self._receive(min(wait, remaining)))
            except asyncio.CancelledError:
                # The balance will still answer; that reply must not be taken for the next
                # command's (MT-SICS: cancel with C where available, else drop the input).
                self._interrupted = True
                self.channel.mark_stale()
                raise
            except BalanceError as exc:
                if exc.is_timeout:  # a late reply may still come: same treatment
                    self._interrupted = True
                raise
        logger.debug("[%s] %s -> %s", self.name, command, [r.raw for r in replies])
        return replies

    async def _cancel_pending(self) -> None:
        """After an interrupted exchange: ``C`` (cancel all) when listed, then drop input."""
        self._interrupted = False
        if self.commands is not None and "C" in self.commands:
            try:
                with self.translated():
                    await self.channel.send("C")
                for _ in range(16):  # the old reply, then C B … C A
                    reply = await self._receive(self.timeout)
                    if reply.ident == "C" and reply.status == "A":
                        break
            except BalanceError as exc:
                if exc.is_disconnected:  # the balance is gone: the next command cannot go
                    raise
                logger.warning("[%s] cancel after interruption failed: %s", self.name, exc)
        self.channel.mark_stale()

    async def _single(self, command: str, ident: str, timeout: float | None = None) -> SicsReply:
        replies = await self.exchange(command, timeout)
        if len(replies) != 1:
            raise BalanceError(f"{command}: expected one reply line", GARBLED, self.name)
        with self.translated():
            return check_status(replies[0], ident)

    # ---------------------------------------------------------------- identity

    async def supported_commands(self) -> dict[str, int]:
        """Return command → level from ``I0`` (the authoritative list)."""
        replies = await self.exchange("I0")
        with self.translated():
            return parse_commands(replies)

    async def _text(self, command: str) -> str:
        reply = await self._single(command, command)
        if len(reply.fields) != 1:
            raise BalanceError(f"{command}: expected one quoted field", GARBLED, self.name)
        return reply.fields[0]

    async def identify(self) -> BalanceInfo:
        """Read model and capacity (``I2``), firmware (``I3``) and serial number (``I4``)."""
        model_text = await self._text("I2")
        firmware = await self._text("I3")
        serial_number = await self._text("I4")
        parts = model_text.split()
        capacity = 0.0
        model = model_text
        if len(parts) >= 3 and parts[-1] in UNITS_TO_GRAM:
            try:
                capacity = float(parts[-2]) * UNITS_TO_GRAM[parts[-1]]
                model = " ".join(parts[:-2])
            except ValueError:
                pass
        return BalanceInfo(model, capacity, serial_number, firmware, dict(self.commands or {}))

    async def levels(self) -> str:
        """Return the implemented MT-SICS levels from ``I1`` (e.g. ``01``)."""
        reply = await self._single("I1", "I1")
        if not reply.fields:
            raise BalanceError("I1: no level field", GARBLED, self.name)
        return reply.fields[0]

    async def reset(self) -> str:
        """Reset the balance to its power-on state without zeroing (``@``); return its S/N.

        ``@`` also ends ``SIR`` streaming and cancels a pending command.
        """
        reply = await self._single("@", "I4")
        return reply.fields[0] if reply.fields else ""

    # ---------------------------------------------------------------- weighing

    async def weigh(self, timeout: float | None = None) -> WeightReading:
        """Return the next stable net reading in g (``S``).

        Parameters
        ----------
        timeout
            How long to wait for the balance, in s (default :attr:`stable_timeout`).

        Raises
        ------
        BalanceError
            ``S I`` when the balance found no stable weight in its own stability time,
            ``S +``/``S -`` for overload/underload, ``TIMEOUT`` when it said nothing.
        """
        reply = await self._single("S", "S", self.stable_timeout if timeout is None else timeout)
        return self._weight(reply)

    async def weigh_immediately(self) -> WeightReading:
        """Return the current net reading in g, stable or dynamic (``SI`` → ``S S``/``S D``)."""
        reply = await self._single("SI", "S")
        return self._weight(reply)

    def _weight(self, reply: SicsReply) -> WeightReading:
        with self.translated():
            return parse_weight(reply)

    async def zero(self, immediately: bool = False) -> None:
        """Set zero (``Z``, waits for stability; ``ZI`` zeroes the current value at once)."""
        command = "ZI" if immediately else "Z"
        timeout = self.timeout if immediately else self.stable_timeout
        await self._single(command, command, timeout)

    async def tare(self, immediately: bool = False) -> float:
        """Tare the load (``T`` stable / ``TI`` immediate); return the stored tare in g."""
        command = "TI" if immediately else "T"
        timeout = self.timeout if immediately else self.stable_timeout
        reply = await self._single(command, command, timeout)
        return self._tare_value(reply)

    async def tare_weight(self) -> float:
        """Return the stored tare in g (``TA``)."""
        return self._tare_value(await self._single("TA", "TA"))

    async def clear_tare(self) -> None:
        """Clear the tare memory (``TAC``)."""
        await self._single("TAC", "TAC")

    def _tare_value(self, reply: SicsReply) -> float:
        if len(reply.fields) != 2 or reply.fields[1] not in UNITS_TO_GRAM:
            raise BalanceError(f"garbled tare reply {reply.raw!r}", GARBLED, self.name)
        try:
            value = float(reply.fields[0])
        except ValueError:
            raise BalanceError(f"garbled tare reply {reply.raw!r}", GARBLED, self.name) from None
        if not math.isfinite(value):
            raise BalanceError(f"garbled tare reply {reply.raw!r}", GARBLED, self.name)
        return value * UNITS_TO_GRAM[reply.fields[1]]

    async def stream(self) -> AsyncGenerator[WeightReading, None]:
        """Yield every reading the balance sends after ``SIR`` until the consumer stops;
        then ``@`` ends the stream. The channel stays locked while streaming."""
        self._require("SIR")
        async with self.channel.lock:
            with self.translated():
                await self.channel.send("SIR")
                try:
                    while True:
                        yield self._weight(await self._receive(self.timeout))
                finally:
                    await self.channel.send("@")
                    for _ in range(MAX_LINES):  # readings still in flight, then I4 A
                        reply = await self._receive(self.timeout)
                        if reply.ident == "I4":
                            break
                    else:
                        self.channel.mark_stale()
                        raise BalanceError("streaming did not stop after @", GARBLED, self.name)
