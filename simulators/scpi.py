"""The instrument side of SCPI: header matching, an error queue, fault handling.

Headers are declared in SCPI notation (``SOURce1:CCURent:CURRent``): each node matches its
short form (the capitals) or its long form, case-insensitively, with an optional numeric
suffix that defaults to 1. Thorlabs' ``CCURENT`` is the long form of ``CCURent``; the
correctly spelled ``CCURRENT`` is refused with ``-113``, as the real controller does.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Awaitable, Callable

import numpy as np

from pmt_lab.simulators.faults import Fault, FaultPlan
from pmt_lab.simulators.server import Connection, LineDevice

logger = logging.getLogger(__name__)

Handler = Callable[[list[str]], Awaitable[str | None]]
"""Called with the arguments; returns the reply line for a query, ``None`` for a set."""

_SUFFIX = re.compile(r"^([A-Za-z*]+?)(\d*)$")


def _node_matches(pattern: str, token: str) -> bool:
    pattern_match = _SUFFIX.match(pattern)
    token_match = _SUFFIX.match(token)
    if pattern_match is None or token_match is None:
        return False
    mnemonic, suffix = pattern_match.groups()
    word, given = token_match.groups()
    if (given or "1") != (suffix or "1"):
        return False
    short = "".join(c for c in mnemonic if c.isupper() or c == "*")
    return word.upper() in (short.upper(), mnemonic.upper())


def header_matches(pattern: str, header: str) -> bool:
    """True when ``header`` (as sent) names the declared ``pattern``."""
    want = pattern.lstrip(":").split(":")
    got = header.lstrip(":").split(":")
    return len(want) == len(got) and all(map(_node_matches, want, got))


class ScpiSimulator(LineDevice):
    """A newline-framed SCPI instrument with a bounded error queue.

    Subclasses register handlers with :meth:`command`. ``*CLS`` and ``SYST:ERR?`` are built
    in. Faults: ``TIMEOUT`` (no reply to a query), ``GARBAGE`` (random reply bytes), ``BUSY``
    (a set command is not executed, ``-200`` queued), ``DISCONNECT`` (connection dropped).
    """

    terminator = b"\n"
    queue_size = 30

    def __init__(self, *, seed: int = 0, faults: FaultPlan | None = None) -> None:
        self.faults = faults or FaultPlan()
        self.rng = np.random.default_rng(seed)
        self.error_queue: list[tuple[int, str]] = []
        self._commands: list[tuple[str, bool, Handler]] = []
        self.received: list[str] = []
        self.command("*CLS", False, self._cls)
        self.command("SYSTem:ERRor", True, self._next_error)
        self.command("SYSTem:ERRor:NEXT", True, self._next_error)

    def command(self, header: str, query: bool, handler: Handler) -> None:
        """Register ``header`` (``query`` True for the ``?`` form)."""
        self._commands.append((header, query, handler))

    def push_error(self, code: int, message: str) -> None:
        """Queue an error (``-350 Queue overflow`` replaces the last slot when full)."""
        if len(self.error_queue) >= self.queue_size:
            self.error_queue[-1] = (-350, "Queue overflow")
        else:
            self.error_queue.append((code, message))

    async def _cls(self, args: list[str]) -> None:
        self.error_queue.clear()
        return None

    async def _next_error(self, args: list[str]) -> str:
        if not self.error_queue:
            return '+0,"No error"'
        code, message = self.error_queue.pop(0)
        return f'{code:+d},"{message}"'

    async def handle(self, line: bytes, conn: Connection) -> None:
        """Parse ``HEADER[?] [arg[,arg]]`` and dispatch."""
        text = line.decode("ascii", errors="replace").strip()
        self.received.append(text)
        if self.faults.take(Fault.DISCONNECT):
            conn.close()
            return
        header, _, rest = text.partition(" ")
        query = header.endswith("?")
        header = header.rstrip("?")
        args = [a.strip() for a in rest.split(",")] if rest.strip() else []
        if query and self.faults.take(Fault.TIMEOUT):
            return
        if query and self.faults.take(Fault.GARBAGE):
            noise = self.rng.integers(0, 256, size=int(self.rng.integers(2, 20)), dtype=np.uint8)
            await conn.write(noise.tobytes().replace(b"\n", b"") + b"\n")
            return
        for pattern, is_query, handler in self._commands:
            if is_query == query and header_matches(pattern, header):
                if not query and self.faults.take(Fault.BUSY):
                    self.push_error(-200, "Execution error;instrument busy")
                    return
                try:
                    reply = await handler(args)
                except ValueError as exc:
                    self.push_error(-224, f"Illegal parameter value;{exc}")
                    reply = None
                if query and reply is not None:
                    await conn.write(reply.encode("ascii") + b"\n")
                return
        self.push_error(-113, "Undefined header")
        logger.info("[scpi-sim] undefined header %r", text)


def parse_number(args: list[str], low: float, high: float) -> float:
    """One numeric argument within [low, high] (raises ValueError → ``-224``)."""
    if len(args) != 1:
        raise ValueError("one number expected")
    value = float(args[0])
    if not low <= value <= high:
        raise ValueError(f"{value} outside {low}..{high}")
    return value


def parse_switch(args: list[str]) -> bool:
    """One boolean argument (``ON``/``OFF``/``1``/``0``)."""
    if len(args) != 1 or args[0].upper() not in ("ON", "OFF", "1", "0"):
        raise ValueError("ON or OFF expected")
    return args[0].upper() in ("ON", "1")
