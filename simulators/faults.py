"""Faults a simulator injects on demand, from its config or from a test.

Each fault is either always on (``count=None``) or on for the next ``count`` commands.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum


class Fault(StrEnum):
    """What can go wrong on the wire or in the instrument."""

    DISCONNECT = "disconnect"
    """Drop the connection when the next command arrives."""
    TIMEOUT = "timeout"
    """Read the command and never answer it."""
    GARBAGE = "garbage"
    """Answer with random bytes (seeded)."""
    BUSY = "busy"
    """Answer that the command cannot be executed now (MT-SICS ``I``, SCPI error -200…)."""
    OVERLOAD = "overload"
    """The instrument reports overload (``S +``; lamp over-temperature)."""
    NEVER_STABLE = "never-stable"
    """The balance never settles: ``S`` ends in ``S I``, ``SI`` stays ``S D``."""


class FaultPlan:
    """The faults currently active.

    Parameters
    ----------
    faults
        Faults active from the start (from config), always on.
    """

    def __init__(self, faults: Iterable[Fault | str] = ()) -> None:
        self._active: dict[Fault, int | None] = {Fault(f): None for f in faults}

    def inject(self, fault: Fault | str, count: int | None = None) -> None:
        """Turn ``fault`` on, for ``count`` commands or (``None``) until cleared."""
        if count is not None and count < 1:
            raise ValueError(f"count = {count!r}: must be >= 1 or None")
        self._active[Fault(fault)] = count

    def clear(self, fault: Fault | str | None = None) -> None:
        """Turn one fault (or every fault) off."""
        if fault is None:
            self._active.clear()
        else:
            self._active.pop(Fault(fault), None)

    def is_active(self, fault: Fault) -> bool:
        """True when ``fault`` is on (does not consume a count)."""
        return fault in self._active

    def take(self, fault: Fault) -> bool:
        """True when ``fault`` is on for this command; consumes one count."""
        if fault not in self._active:
            return False
        left = self._active[fault]
        if left is not None:
            if left <= 1:
                del self._active[fault]
            else:
                self._active[fault] = left - 1
        return True

    @property
    def active(self) -> frozenset[Fault]:
        """The faults now on."""
        return frozenset(self._active)
