"""What every driver is at the edges of its life: opened, put safe, closed.

A driver used as ``async with Driver(...) as device:`` is opened on entry and, on exit, put
in its safe state (lamp off, input drained) and closed, even when the safe state fails.
This module knows no device; it never imports a transport or a simulator.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import TracebackType
from typing import Self


class AsyncDevice(ABC):
    """Base of the device drivers: the async context manager around open / safe / close."""

    @abstractmethod
    async def open(self) -> None:
        """Connect and identify the device (idempotent)."""

    @abstractmethod
    async def safe_state(self) -> None:
        """Put the device where it can harm nothing (idempotent)."""

    @abstractmethod
    async def close(self) -> None:
        """Release the connection."""

    async def __aenter__(self) -> Self:
        await self.open()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            await self.safe_state()
        finally:
            await self.close()
