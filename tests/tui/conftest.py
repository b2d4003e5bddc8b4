"""Fixtures for the TUI tests: a database with fixed content, a simulated station on a
virtual clock, and the app built on them (no user config, fixed times, seeded noise)."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from pmt_lab.clock import VirtualClock
from pmt_lab.commands.tui_cmd import SimulatedHands
from pmt_lab.config import Settings, load_settings
from pmt_lab.db import Database, open_database
from pmt_lab.db.models import Design, Measurement
from pmt_lab.db.repository import Actor, create_batch, create_samples, record_event, store_file
from pmt_lab.protocols.pmt import PMTParameters
from pmt_lab.station import simulated_station
from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.context import StationContext

EPOCH = dt.datetime(2026, 3, 2, 9, 0, tzinfo=dt.UTC)
ACTOR = Actor(operator="tester", station="test-station (simulated)")
#: Short enough intervals that a whole protocol needs few prompts (validated ranges).
FAST = PMTParameters(weigh_interval=4 * 3600.0, swelling_min=12 * 3600.0, wash=600.0, drying=3600.0)


@pytest.fixture(scope="session")
def dome_files() -> dict[str, tuple[str, bytes]]:
    """One real dome design's files (role → (name, bytes)), computed once per session."""
    from pmt_lab.design.exports import write_all
    from pmt_lab.design.pipeline import DesignParameters, design
    from pmt_lab.design.targets import builtin_target

    result = design(builtin_target("dome"), DesignParameters())
    with tempfile.TemporaryDirectory() as tmp:
        files = write_all(result, Path(tmp))
        return {role: (Path(p).name, Path(p).read_bytes()) for role, p in files.items() if p}


@pytest.fixture
def fixed_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """Rows the repository stamps itself get fixed, increasing times."""
    ticks = iter(range(10**6))

    def utcnow() -> dt.datetime:
        return EPOCH + dt.timedelta(seconds=next(ticks))

    import pmt_lab.db.models as models
    import pmt_lab.db.repository as repository

    monkeypatch.setattr(repository, "utcnow", utcnow)
    for column in (models.Batch.created_at, models.Sample.created_at, models.Design.created_at):
        monkeypatch.setattr(column.property.columns[0].default, "arg", lambda ctx: utcnow())
    monkeypatch.setattr(
        models.Measurement.time.property.columns[0].default, "arg", lambda c: utcnow()
    )
    monkeypatch.setattr(
        models.Measurement.recorded_at.property.columns[0].default, "arg", lambda c: utcnow()
    )


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return load_settings(
        overrides={"database.url": f"sqlite:///{tmp_path / 'tui.sqlite'}"}
    ).settings


@pytest.fixture
def db(
    settings: Settings, fixed_time: None, dome_files: dict[str, tuple[str, bytes]]
) -> Iterator[Database]:
    """Batch PF-01 with samples PF-01-01…03; PF-01-01 carries the dome design; two
    coupon readings of PF-01-02."""
    database = open_database(settings)
    with database.write() as session:
        batch = create_batch(session, ACTOR, "PF-01", "PDMS 10:1", "fixture batch")
        samples = create_samples(session, ACTOR, batch, ["PF-01-01", "PF-01-02", "PF-01-03"])
        hashes = {
            role: store_file(session, database.store, data, f"design-{role}", name)
            for role, (name, data) in dome_files.items()
        }
        report = json.loads(dome_files["report"][1])
        design = Design(
            target="dome",
            parameters=report["parameters"],
            shrink_ratios=report["shrink_ratios"],
            printer_profile=report["parameters"]["printer"],
            files=hashes,
            operator=ACTOR.operator,
            station=ACTOR.station,
        )
        session.add(design)
        session.flush()
        samples[0].design_id = design.id
        record_event(
            session, ACTOR, "design.attached", {"design_id": design.id}, sample_id=samples[0].id
        )
        for step, region, value in ((1, "irr", 20.02), (1, "non", 19.97)):
            session.add(
                Measurement(
                    sample_id=samples[1].id,
                    step=step,
                    quantity="length",
                    region=region,
                    value=value,
                    unit="mm",
                    operator=ACTOR.operator,
                    station=ACTOR.station,
                )
            )
    yield database
    database.dispose()


@dataclass
class Bench:
    """What a test needs besides the app."""

    clock: VirtualClock
    context: StationContext


@pytest.fixture
def usb_folder(tmp_path: Path) -> Path:
    """The simulated printer's USB stick."""
    return tmp_path / "usb"


@pytest.fixture
def bench(settings: Settings, db: Database, usb_folder: Path) -> Bench:
    clock = VirtualClock(wall_start=EPOCH, idle_jumps=False)
    usb = usb_folder

    def open_station() -> contextlib.AbstractAsyncContextManager[Any]:
        return simulated_station(settings, clock, usb_folder=usb)

    context = StationContext(
        db,
        ACTOR,
        open_station,
        simulated=True,
        params=FAST,
        hands=lambda station: SimulatedHands(station, 0),
        caliper=lambda station: station.bench.caliper if station.bench else None,
    )
    return Bench(clock, context)


@pytest.fixture
def app(bench: Bench) -> PmtLabApp:
    return PmtLabApp(bench.context)
