"""``pmt-lab tui`` (and ``pmt-lab`` with no arguments): the bench TUI, composed here.

This is a composition root: it decides whether the station is real (every device has a
real URL in the config) or simulated (the built-in simulators, clearly labelled, on a
clock whose speed the technician can switch), and hands the app a
:class:`~pmt_lab.tui.context.StationContext`. The app itself never imports a simulator.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import logging
import os
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from pmt_lab.clock import ScaledClock, SystemClock
from pmt_lab.commands.common import add_db_option, add_operator_option, load_from_args
from pmt_lab.config import CaliperSection, Settings
from pmt_lab.db import Database, open_database
from pmt_lab.db.repository import Actor
from pmt_lab.errors import BadInputError
from pmt_lab.protocols.operator import Confirmation, TextRequest
from pmt_lab.protocols.recorder import RunState
from pmt_lab.station import Station, StationEvaluator, open_real_station, simulated_station

logger = logging.getLogger(__name__)

#: Clock speeds the fast-forward key cycles through on a simulated station.
SIM_SPEEDS = (1.0, 10.0, 60.0, 600.0, 3600.0)
SIMULATED_SUFFIX = " (simulated)"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``tui`` command."""
    parser = subparsers.add_parser(
        "tui", help="the bench TUI (also `pmt-lab` with no arguments, in a terminal)"
    )
    add_db_option(parser)
    add_operator_option(parser)
    parser.add_argument(
        "--simulated",
        action="store_true",
        help="use the simulated station even if real devices are configured",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulated station only: clock seconds per wall second to start with "
        "(the f key cycles 1, 10, 60, 600, 3600)",
    )
    parser.add_argument(
        "--watch",
        action="store_true",
        help="watch only: show the station's runs, never open a device, refuse every action",
    )
    parser.set_defaults(handler=run)


def is_simulated(settings: Settings) -> bool:
    """Whether the config names no real instrument (every device ``sim``)."""
    return all(s.url == "sim" for s in (settings.balance, settings.lamp, settings.radiometer))


class SimulatedHands:
    """The simulated bench's physical side: what a confirmation does to the simulators.

    Reuses the dry run's scripted technician: confirming "place the film on the
    balance" puts a swelling film on the simulated pan, "press Print" starts the printer
    simulator, and so on. The technician still types every measurement.
    """

    def __init__(self, station: Station, seed: int, scan_folder: Path | None = None) -> None:
        from pmt_lab.dryrun import ScriptedTechnician

        self.technician = ScriptedTechnician(station, seed, scan_folder=scan_folder)
        self.script = self.technician.operator()

    async def confirmed(self, request: Confirmation) -> None:
        """Act out the confirmed request on the simulators."""
        await self.script.confirm(request)

    async def suggested_text(self, request: TextRequest) -> str | None:
        """At the scan prompt: morph the film the printer exposed, scan it, offer the STL."""
        if request.key != "scan/file" or self.technician.scan_folder is None:
            return None
        return await self.technician.scan(request)

    def resumed(self, state: RunState) -> None:
        """A resumed run: the film has been in the monomer since its checkpoint."""
        swelling = state.steps.get("swelling")
        if swelling is not None and "immersed_at" in swelling.data:
            self.technician.immersed_at = float(swelling.data["immersed_at"])


class ConfiguredCaliper:
    """The station's caliper readout (``caliper.url``), opened for each reading, so a cable
    plugged in after start-up is found and a lost one costs only that reading."""

    def __init__(self, section: CaliperSection) -> None:
        self.section = section

    async def read(self) -> float:
        """One reading from the readout, mm."""
        from pmt_lab.drivers.connect import caliper_from_config

        async with caliper_from_config(self.section) as caliper:
            return await caliper.read()


def continued_clock(db: Database, station: str, speed: float) -> ScaledClock:
    """The simulated station's clock, going on from its newest run's last checkpoint.

    A simulated bench has no wall clock of its own: restarted at 0 it would put a resumed
    run's readings before its earlier ones (negative elapsed times, audit times going
    backwards, a swelling "-64.7 h" old). Its time and wall time continue from the last
    checkpoint of the station's most recently written run (none: from 0, now); the time
    the program was closed does not pass on a simulated bench.
    """
    from sqlalchemy import select

    from pmt_lab.db.models import Run

    with db.read() as session:
        row = session.scalars(
            select(Run).where(Run.station == station).order_by(Run.updated_at.desc()).limit(1)
        ).first()
        state = dict(row.state or {}) if row is not None else {}
    base = float(state.get("protocol_time") or 0.0)
    wall = state.get("wall_time")
    start = dt.datetime.fromisoformat(wall) if isinstance(wall, str) else None
    if start is not None and start.tzinfo is None:
        start = start.replace(tzinfo=dt.UTC)
    if start is None or base <= 0:
        return ScaledClock(speed)
    logger.info("simulated clock goes on from %.0f s (%s)", base, start.isoformat())
    return ScaledClock(speed, start, base=base)


def build_context(
    settings: Settings, db: Database, operator: str, *, simulated: bool, speed: float
) -> Any:
    """The app's context: a real station from the config, or the simulated one."""
    from pmt_lab.tui.context import StationContext

    if not speed > 0:
        raise BadInputError(f"--speed {speed:g}: must be above 0")
    name = settings.station.name + (SIMULATED_SUFFIX if simulated else "")
    actor = Actor(operator=operator, station=name)

    def evaluator_for(sample_id: int, target: str) -> StationEvaluator:
        return StationEvaluator(db, sample_id, target, actor)

    if simulated:
        clock = continued_clock(db, name, speed)
        # the simulated USB stick is one folder under the data folder: a run paused before
        # the post-cure finds its job on it after a restart (a temporary one was new each time)
        usb = settings.database.data_dir / "simulated-usb"

        def open_sim() -> contextlib.AbstractAsyncContextManager[Station]:
            return simulated_station(settings, clock, usb_folder=usb)

        seed = settings.balance.sim_seed
        return StationContext(
            db,
            actor,
            open_sim,
            simulated=True,
            hands=lambda station: SimulatedHands(
                station, seed, settings.database.data_dir / "simulated-scans"
            ),
            evaluator_for=evaluator_for,
            caliper=lambda station: station.bench.caliper if station.bench else None,
            speeds=tuple(sorted({speed, *SIM_SPEEDS})),
        )

    @contextlib.asynccontextmanager
    async def open_real() -> AsyncIterator[Station]:
        station = await open_real_station(settings, SystemClock())
        async with station:
            yield station

    reader = (
        None
        if settings.caliper.url in ("manual", "sim", "")
        else ConfiguredCaliper(settings.caliper)
    )
    return StationContext(
        db,
        actor,
        open_real,
        simulated=False,
        evaluator_for=evaluator_for,
        caliper=None if reader is None else (lambda station: reader),
    )


def run(args: argparse.Namespace) -> int:
    """Open the TUI on the configured station (simulated when none is configured)."""
    from pmt_lab.tui.app import PmtLabApp

    settings = load_from_args(args).settings
    db = open_database(settings)
    operator = getattr(args, "operator", None) or settings.station.operator
    simulated = bool(getattr(args, "simulated", False)) or is_simulated(settings)
    context = build_context(
        settings, db, operator, simulated=simulated, speed=float(getattr(args, "speed", 1.0))
    )
    if os.environ.get(SERVED_CLIENT_ENV):
        log_served_app(settings.database.data_dir / "logs" / "served.log")
    watch_only = bool(getattr(args, "watch", False))
    notifier = None if watch_only else station_notifier(settings, db, operator)
    context.notifier, context.prompt_idle = notifier, settings.notify.prompt_idle
    take_bench(context, settings, operator, watch_only=watch_only)
    try:
        PmtLabApp(context, offer_resume=context.watch is None).run()
    finally:
        if notifier is not None:
            notifier.close(settings.notify.drain)
        if context.bench is not None:
            context.bench.release()
        db.dispose()
    return 0


#: Set by ``pmt-lab serve`` for the app it starts per browser: the browser's address.
SERVED_CLIENT_ENV = "PMT_SERVE_CLIENT"


def log_served_app(path: Path) -> None:
    """Warnings of an app served to a browser go to ``path`` too: textual-serve keeps the
    app's stderr only in memory, and a 36 h run's device faults must be findable."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setLevel(logging.WARNING)
    handler.setFormatter(
        logging.Formatter(f"%(asctime)s [{os.getpid()}] %(levelname)s %(name)s: %(message)s")
    )
    logging.getLogger().addHandler(handler)


def take_bench(context: Any, settings: Settings, operator: str, *, watch_only: bool) -> None:
    """Take the station's bench lock for ``context``, or make it a watcher.

    ``--watch`` watches without asking; otherwise the first TUI of the station gets the
    bench and every later one watches, told who holds it.
    """
    from pmt_lab.bench_lock import BenchLock, lock_path

    client = os.environ.get(SERVED_CLIENT_ENV)
    via = f"browser {client}" if client else "terminal"
    bench = BenchLock(lock_path(settings.database.data_dir, context.actor.station), operator, via)
    context.bench = bench
    if watch_only:
        context.read_only = True
        context.watch = "this session was opened read-only (--watch)"
    elif not bench.acquire():
        context.watch = bench.held_by()


def station_notifier(settings: Settings, db: Database, operator: str) -> Any:
    """The notifier for ``notify.urls`` (``None`` without any); its retry records go to
    the run's audit log."""
    from pmt_lab.notify import database_recorder, notifier_from_settings

    actor = Actor(operator=operator, station=settings.station.name)
    return notifier_from_settings(
        settings.notify, database_recorder(db, actor, lambda: dt.datetime.now(dt.UTC))
    )


def interactive() -> bool:
    """Whether stdin and stdout are a terminal (the TUI needs one)."""
    return sys.stdin.isatty() and sys.stdout.isatty()
