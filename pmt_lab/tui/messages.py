"""Messages the TUI's workers and the protocol listener post (attributes down, messages up).

High-rate ones (countdown progress) are coalesced: the listener keeps only the newest
and posts at most one message until the screen has taken it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from textual.message import Message

from pmt_lab.protocols.engine import EngineEvent


@dataclass
class EngineUpdate(Message):
    """An event of the running protocol (step started, reading, prompt, …)."""

    event: EngineEvent


class ProgressTick(Message):
    """The newest countdown progress is waiting to be shown (coalesced)."""

    def can_replace(self, message: Message) -> bool:
        """A newer tick makes an older one pointless."""
        return isinstance(message, ProgressTick)


@dataclass
class RunFinished(Message):
    """The protocol run ended (completed, aborted, scrapped)."""

    run_id: int
    status: str
    message: str


@dataclass
class HazardChanged(Message):
    """UV is on (``text`` says what) or off (``text`` empty)."""

    text: str


@dataclass
class StationReady(Message):
    """The station's devices are open (or failed to open: ``error``)."""

    error: str = ""


@dataclass
class DeviceChecked(Message):
    """A device check finished: its state and what it said."""

    name: str
    state: str
    detail: str
    reading: str = ""


@dataclass
class DesignDone(Message):
    """A design computed in a worker was stored (or failed)."""

    design_id: int | None
    summary: dict[str, Any]
    error: str = ""
