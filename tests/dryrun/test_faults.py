"""Faults during a dry run: each pauses with a clear message, leaves the devices safe, and
the run goes on once the (scripted) technician has cleared it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import select

from pmt_lab.config import load_settings
from pmt_lab.db import Database, open_database
from pmt_lab.db.models import Event, Measurement
from pmt_lab.db.repository import Actor
from pmt_lab.dryrun import DryRunConfig, run_dry
from pmt_lab.protocols.engine import EngineEvent, ProtocolRun
from pmt_lab.simulators.faults import Fault
from pmt_lab.station import Station

ACTOR = Actor("ada", "bench-1")


def _db(tmp_path: Path) -> tuple[Database, Any]:
    settings = load_settings(overrides={"database.url": f"sqlite:///{tmp_path / 'f.sqlite'}"})
    return open_database(settings.settings), settings.settings


async def _dry_run_with(
    tmp_path: Path, when: str, inject: Any
) -> tuple[Database, int, list[str], Station]:
    db, settings = _db(tmp_path)
    statuses: list[str] = []
    holder: dict[str, Any] = {}

    def on_start(station: Station, run: ProtocolRun) -> None:
        holder["station"] = station
        seen = {"n": 0}

        def listener(event: EngineEvent) -> None:
            if event.kind == "status":
                statuses.append(f"{event.payload['status']}: {event.payload['message']}")
            if event.kind == when:
                seen["n"] += 1
                if seen["n"] == 3:
                    inject(station)

        run.listeners.append(listener)

    result = await run_dry(
        db,
        settings,
        ACTOR,
        config=DryRunConfig(seed=1, target="calibration-pattern"),
        on_start=on_start,
    )
    assert result.status == "completed"
    return db, result.run_id, statuses, holder["station"]


def _kinds(db: Database, run_id: int, step: str) -> list[str]:
    with db.read() as session:
        return [
            e.kind
            for e in session.scalars(
                select(Event).where(Event.run_id == run_id, Event.step == step).order_by(Event.id)
            )
        ]


async def test_balance_disconnect_mid_swelling(tmp_path: Path) -> None:
    def unplug(station: Station) -> None:
        assert station.bench is not None
        station.bench.balance_sim.faults.inject(Fault.DISCONNECT)

    db, run_id, statuses, _ = await _dry_run_with(tmp_path, "weighing", unplug)
    paused = [s for s in statuses if s.startswith("paused")]
    assert len(paused) == 1 and "balance" in paused[0].lower()
    kinds = _kinds(db, run_id, "swelling")
    fault = kinds.index("step.fault")
    assert kinds[fault + 1 : fault + 3] == ["operator.chose", "step.resumed"]
    with db.read() as session:
        safe = session.scalars(
            select(Event).where(Event.run_id == run_id, Event.kind == "devices.safe")
        ).all()
        assert any(e.payload["why"] == "fault in swelling" for e in safe)
        weighings = session.scalars(
            select(Measurement).where(Measurement.run_id == run_id, Measurement.quantity == "mass")
        ).all()
    times = [m.time for m in weighings]
    assert len(set(times)) == len(times)  # nothing recorded twice across the fault


async def test_lamp_lost_mid_postcure_is_interrupted_then_repeated(tmp_path: Path) -> None:
    def trip(station: Station) -> None:
        assert station.bench is not None
        station.bench.lamp_sim.faults.inject(Fault.DISCONNECT)

    db, run_id, statuses, station = await _dry_run_with(tmp_path, "irradiance", trip)
    assert any(s.startswith("paused") and "lamp" in s.lower() for s in statuses)
    kinds = _kinds(db, run_id, "postcure")
    assert "step.fault" in kinds and "step.interrupted" in kinds and "step.repeat" in kinds
    assert kinds[-1] == "step.completed"
    repeat = kinds.index("step.repeat")
    assert "lamp.on" in kinds[repeat:] and "lamp.off" in kinds[repeat:]


async def test_printer_refusing_the_job_pauses_then_prints(tmp_path: Path) -> None:
    def busy(station: Station) -> None:
        assert station.bench is not None and station.bench.printer_sim is not None
        station.bench.printer_sim.faults.inject(Fault.BUSY)

    db, run_id, statuses, _ = await _dry_run_with(tmp_path, "step.started", busy)
    assert any(s.startswith("paused") and "busy" in s.lower() for s in statuses)
    kinds = _kinds(db, run_id, "exposure")
    assert kinds.count("job.delivered") == 1 and kinds.count("exposure.record") == 1
    assert "step.fault" in kinds and "step.interrupted" not in kinds  # LCD never lit
