"""What the TUI is given: the database, who is acting, and how to open the station.

The composition root (:mod:`pmt_lab.commands.tui_cmd`, tests) builds a
:class:`StationContext`; the app only calls what is in it, so it never chooses between
real and simulated devices and never imports a simulator.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from contextlib import AbstractAsyncContextManager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from pmt_lab.bench_lock import BenchLock
from pmt_lab.db import Database
from pmt_lab.db.repository import Actor
from pmt_lab.notify import Notifier
from pmt_lab.protocols.engine import ProtocolDefinition
from pmt_lab.protocols.operator import Confirmation, TextRequest
from pmt_lab.protocols.pmt import PMT_PROTOCOL, PMTParameters
from pmt_lab.protocols.pmt_devices import ScanEvaluator
from pmt_lab.protocols.recorder import RunState

if TYPE_CHECKING:
    from pmt_lab.station import Station

logger = logging.getLogger(__name__)


class BenchHands(Protocol):
    """What happens on a simulated bench when the technician confirms a prompt.

    At a real bench the person does it (puts the film on the pan, presses Print); on a
    simulated station someone has to act on the simulators, and the composition root
    passes an object that does. ``None`` at a real station.
    """

    async def confirmed(self, request: Confirmation) -> None:
        """Act out what the confirmed request asked for."""
        ...

    def resumed(self, state: RunState) -> None:
        """Rebuild the bench's physical state from a resumed run's checkpoints."""
        ...

    async def suggested_text(self, request: TextRequest) -> str | None:
        """What the bench offers as the answer to a text prompt (the scan it exported),
        or None; the technician can still type something else."""
        ...


class CaliperReader(Protocol):
    """A caliper readout: one reading in mm per call."""

    async def read(self) -> float:
        """Return the current reading, mm."""
        ...


@dataclass
class StationContext:
    """Everything the app needs, built by the composition root.

    Parameters
    ----------
    db
        The open sample database.
    actor
        Operator and station recorded with everything the app writes.
    open_station
        Opens the station's devices (an async context manager leaving them safe).
    simulated
        Whether ``open_station`` gives simulated devices (the app says so on every screen).
    params
        Parameters of new runs (the PMT protocol's, validated).
    hands
        Acts on the simulated bench for confirmed prompts (``None`` at a real bench).
    evaluator_for
        Builds the scan evaluator for a run's sample and target, or ``None``.
    caliper
        Opens the caliper readout (the Measurements screen's "read caliper"), or ``None``.
    speeds
        Clock speeds the fast-forward key cycles through (simulated clocks only).
    protocol
        The protocol new runs follow (the PMT protocol).
    notifier
        Tells the technician when a run needs them (``notify.urls``), or ``None``.
    prompt_idle
        A prompt is notified only when no prompt was answered for this long, s.
    watch
        Why this app only watches (``--watch``, or who holds the bench), or ``None`` when
        it controls the bench: a watcher never opens the station and refuses every action.
    bench
        The station's bench lock: its holder publishes its Run screen beside it for
        watchers and dashboards; a watcher that was not asked to watch takes the bench
        when it is free and the technician tries to act.
    read_only
        Watch only, always (``--watch``): never take the bench.
    """

    db: Database
    actor: Actor
    open_station: Callable[[], AbstractAsyncContextManager[Station]]
    simulated: bool
    params: PMTParameters = field(default_factory=PMTParameters)
    hands: Callable[[Station], BenchHands] | None = None
    evaluator_for: Callable[[int, str], ScanEvaluator] | None = None
    caliper: Callable[[Station], CaliperReader | None] | None = None
    speeds: tuple[float, ...] = ()
    protocol: ProtocolDefinition = PMT_PROTOCOL
    notifier: Notifier | None = None
    prompt_idle: float = 300.0
    watch: str | None = None
    bench: BenchLock | None = None
    read_only: bool = False
