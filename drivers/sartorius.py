"""Sartorius balances speaking SBI, behind the same :class:`~pmt_lab.drivers.balance.Balance`
interface as MT-SICS.

Wire facts (Sartorius SBI data output; research/hardware.md §3.2, from public drivers, not
verified on hardware): commands are ``ESC`` + token + CR LF (``ESC P`` print, ``ESC T``
tare/zero, ``ESC V`` zero, ``ESC x1_``/``x2_``/``x3_`` model / serial / software). A reading
is the 16-character form ``±`` + space + 8 value characters + space + 3 unit characters, or
the 22-character form with a 6-character ID in front (``N     +    0.006 g``). **Stability is
signalled by the unit: it is blank while the reading moves.** Errors are text lines:
``High``/``ERR 55`` overload, ``Low``/``ERR 54`` underload, ``Stat`` (busy, no value),
``ERR 10``/``ERR 11`` tare not possible. SBI has no "wait until stable" command, so
:meth:`SartoriusBalance.weigh` polls on wall time up to its stability timeout.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
from collections.abc import AsyncGenerator

from pmt_lab.drivers.balance import BalanceInfo, WeightReading
from pmt_lab.drivers.errors import GARBLED, BalanceError
from pmt_lab.drivers.line import LineDevice
from pmt_lab.drivers.mt_sics import UNITS_TO_GRAM
from pmt_lab.drivers.transport import CRLF, Transport

logger = logging.getLogger(__name__)

ESC = "\x1b"
_READING = re.compile(
    r"^(?:(?P<id>[A-Za-z][A-Za-z0-9 ]{5}))?(?P<sign>[+\- ])\s*(?P<value>\d+(?:\.\d+)?)"
    r"\s*(?P<unit>[A-Za-z]{0,3})\s*$"
)
_ERRORS = {
    "HIGH": ("overload: the load exceeds the weighing range", "SBI HIGH"),
    "ERR 55": ("overload: the load exceeds the weighing range", "SBI HIGH"),
    "LOW": ("underload: weighing pan missing or load below zero", "SBI LOW"),
    "ERR 54": ("underload: weighing pan missing or load below zero", "SBI LOW"),
    "STAT": ("balance busy: no value available", "SBI STAT"),
    "ERR 10": ("tare not possible", "SBI ERR 10"),
    "ERR 11": ("tare not possible", "SBI ERR 11"),
}


def parse_sbi_reading(line: str) -> WeightReading:
    """Parse one SBI data-output line (without CR LF) into a reading in g.

    Raises
    ------
    BalanceError
        The balance's error line (``SBI HIGH``, ``SBI LOW``, ``SBI STAT``…), a unit other
        than g/mg/kg, or ``GARBLED``.
    """
    if any(ord(c) < 0x20 or ord(c) > 0x7E for c in line):
        raise BalanceError(f"garbled reply {line[:40]!r}", GARBLED)
    text = line.strip().upper()
    for key, (message, code) in _ERRORS.items():
        if text == key or text.endswith(key):
            raise BalanceError(message, code)
    match = _READING.match(line)
    if match is None:
        raise BalanceError(f"garbled reply {line[:40]!r}", GARBLED)
    value = float(match.group("value"))
    if match.group("sign") == "-":
        value = -value
    unit = match.group("unit")
    if not unit:
        return WeightReading(value, False, "g", line)  # blank unit: still moving
    if unit not in UNITS_TO_GRAM:
        raise BalanceError(f"reading in unit {unit!r}; set the balance to g", "UNIT")
    return WeightReading(value * UNITS_TO_GRAM[unit], True, unit, line)


class SartoriusBalance(LineDevice):
    """A Sartorius SBI balance. Masses in g, times in s.

    Parameters
    ----------
    transport
        Byte channel (serial settings differ between models: 9600 8O1, 7O1, …).
    stable_timeout
        How long :meth:`weigh` polls for a stable reading, in s.
    poll_interval
        Seconds between polls.
    """

    error_type = BalanceError

    def __init__(
        self,
        transport: Transport,
        *,
        name: str = "balance",
        timeout: float = 2.0,
        stable_timeout: float = 30.0,
        poll_interval: float = 0.2,
    ) -> None:
        super().__init__(transport, CRLF, name, timeout)
        self.stable_timeout = stable_timeout
        self.poll_interval = poll_interval
        self.info: BalanceInfo | None = None

    async def _query(self, token: str) -> str:
        with self.translated():
            return await self.channel.query(ESC + token)

    async def _command(self, token: str) -> None:
        with self.translated():
            await self.channel.write(ESC + token)

    async def open(self) -> None:
        """Open the transport and read model, serial number and software version."""
        await self.open_channel()
        model = (await self._query("x1_")).strip()
        serial_number = (await self._query("x2_")).strip()
        firmware = (await self._query("x3_")).strip()
        self.info = BalanceInfo(model, 0.0, serial_number, firmware, {})
        logger.warning("[%s] Sartorius SBI driver is not verified on hardware", self.name)

    async def safe_state(self) -> None:
        """Nothing to switch off; drop pending input."""
        await self.drop_input("balance")

    async def weigh_immediately(self) -> WeightReading:
        """One ``ESC P`` reading, stable or not."""
        line = await self._query("P")
        with self.translated(self.stale_if_garbled):
            return parse_sbi_reading(line)

    async def weigh(self, timeout: float | None = None) -> WeightReading:
        """Poll until a stable reading (unit shown) or ``SBI UNSTABLE`` after the timeout."""
        limit = self.stable_timeout if timeout is None else timeout
        deadline = time.monotonic() + limit
        while True:
            reading = await self.weigh_immediately()
            if reading.stable:
                return reading
            if time.monotonic() + self.poll_interval > deadline:
                raise BalanceError(
                    f"no stable reading within {limit:g} s", "SBI UNSTABLE", self.name
                )
            await asyncio.sleep(self.poll_interval)

    async def zero(self) -> None:
        """Zero (``ESC V``)."""
        await self._command("V")

    async def tare(self) -> float:
        """Tare (``ESC U``); SBI does not report the tare value, so 0 is returned."""
        await self._command("U")
        return 0.0

    async def stream(self) -> AsyncGenerator[WeightReading, None]:
        """Poll ``ESC P`` continuously (SBI auto-print mode is not used)."""
        while True:
            yield await self.weigh_immediately()
            await asyncio.sleep(self.poll_interval)
