"""The simulated station's clock goes on across restarts: a resumed run's time and wall
time never go backwards (no negative elapsed swelling, no audit times out of order)."""

from __future__ import annotations

import datetime as dt

from pmt_lab.commands.tui_cmd import build_context, continued_clock
from pmt_lab.config import Settings
from pmt_lab.db import Database
from pmt_lab.db.models import Run
from pmt_lab.protocols.recorder import RunState
from tests.tui.conftest import ACTOR, EPOCH, FAST

STATION = "test-station (simulated)"


def _run_row(db: Database, protocol_time: float, wall: dt.datetime) -> None:
    state = RunState(protocol_time=protocol_time, wall_time=wall)
    with db.write() as session:
        session.add(
            Run(
                protocol="pmt",
                protocol_version="1",
                sample_id=1,
                operator=ACTOR.operator,
                station=STATION,
                status="paused",
                started_at=EPOCH,
                updated_at=wall,
                parameters=FAST.model_dump(mode="json"),
                state=state.model_dump(mode="json"),
            )
        )


def test_a_fresh_station_starts_at_zero(db: Database) -> None:
    clock = continued_clock(db, STATION, 60.0)
    assert 0.0 <= clock.monotonic() < 60.0


def test_the_clock_goes_on_from_the_newest_checkpoint(settings: Settings, db: Database) -> None:
    wall = EPOCH + dt.timedelta(hours=65)
    _run_row(db, 50_000.0, EPOCH + dt.timedelta(hours=20))
    _run_row(db, 233_000.0, wall)  # the newest run's checkpoint
    context = build_context(settings, db, "tester", simulated=True, speed=60.0)
    assert context.actor.station == STATION
    clock = continued_clock(db, STATION, 60.0)
    assert 233_000.0 <= clock.monotonic() < 233_060.0
    assert wall <= clock.now() < wall + dt.timedelta(seconds=60)
    clock.set_speed(600.0)  # the speed switch keeps it continuous
    assert clock.monotonic() >= 233_000.0 and clock.now() >= wall


async def test_the_usb_stick_is_the_same_folder_after_a_restart(
    settings: Settings, db: Database
) -> None:
    """A paused run's job file is still on the stick when the app starts again (the
    simulated printer reads it at the post-cure)."""
    folders = []
    for _ in range(2):  # two app starts on the same data folder
        context = build_context(settings, db, "tester", simulated=True, speed=60.0)
        async with context.open_station() as station:
            folders.append(station.printer.usb_folder)
    assert folders[0] == folders[1]
    assert folders[0].is_relative_to(settings.database.data_dir)
    assert folders[0].is_dir()
