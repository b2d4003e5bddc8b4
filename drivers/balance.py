"""What the station needs from an analytical balance, whatever its protocol.

Protocols (issue: mass-constancy checks) depend on :class:`Balance` and
:class:`WeightReading` only; :mod:`pmt_lab.drivers.mt_sics` is the Mettler Toledo
implementation. Masses are in g.
"""

from __future__ import annotations

from collections.abc import AsyncGenerator
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class WeightReading:
    """One weighing.

    Attributes
    ----------
    mass
        Net mass in g (converted from the balance's unit).
    stable
        True when the balance declared the reading stable (MT-SICS ``S S``).
    unit
        The unit the balance sent (``g``, ``mg``, ``kg``).
    raw
        The reply line exactly as received, for the record.
    """

    mass: float
    stable: bool
    unit: str
    raw: str


@dataclass(frozen=True)
class BalanceInfo:
    """Identity of a balance.

    Attributes
    ----------
    model
        Type designation (MT-SICS ``I2``), e.g. ``XS205DU``.
    capacity
        Maximum load in g (0 when the balance does not say).
    serial_number
        ``I4`` serial number.
    firmware
        ``I3`` software version.
    commands
        Commands the balance reports (``I0``) mapped to their MT-SICS level.
    """

    model: str
    capacity: float
    serial_number: str
    firmware: str
    commands: dict[str, int]


class Balance(Protocol):
    """An analytical balance as the protocols use it. All masses in g, times in s."""

    async def open(self) -> None:
        """Connect and identify the balance."""
        ...

    async def close(self) -> None:
        """Leave the balance idle and disconnect."""
        ...

    async def safe_state(self) -> None:
        """Stop any streaming and leave the balance idle (a balance has no hazard)."""
        ...

    async def weigh(self, timeout: float | None = None) -> WeightReading:
        """Return the next *stable* reading."""
        ...

    async def weigh_immediately(self) -> WeightReading:
        """Return the current reading, stable or not."""
        ...

    async def zero(self) -> None:
        """Set the zero point (empty pan)."""
        ...

    async def tare(self) -> float:
        """Tare the current load; return the tare in g."""
        ...

    def stream(self) -> AsyncGenerator[WeightReading, None]:
        """Yield readings continuously until the consumer stops."""
        ...
