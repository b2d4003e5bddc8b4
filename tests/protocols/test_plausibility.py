"""Numbers nobody checked: a swollen length that is not a swelling, a dried length outside
the shrinkage bounds, an exposure confirmed long after its time — each is questioned, kept
only with a reason (recorded), or measured again."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select

from pmt_lab.clock import VirtualClock
from pmt_lab.db import Database
from pmt_lab.db.models import Event, Measurement
from pmt_lab.protocols.engine import ProtocolRun
from pmt_lab.protocols.operator import MeasurementRequest, ScriptedOperator
from pmt_lab.protocols.pmt import PMT_PROTOCOL, PMTParameters
from tests.protocols.test_pmt import ACTOR, FakeStation, db

__all__ = ["db"]

GOOD = {
    "measure_initial": {"irr": 20.0, "non": 20.0},
    "measure_swollen": {"irr": 34.0, "non": 34.0},
    "sandwich": {"irr": 34.0},
    "measure_exposed": {"irr": 33.8},
    "measure_washed": {"irr": 31.0, "non": 30.0},
    "measure_dried": {"irr": 32.7, "non": 21.9},
}


def _run(db: Database, operator: ScriptedOperator) -> ProtocolRun:
    clock = VirtualClock()
    return ProtocolRun.create(
        PMT_PROTOCOL,
        PMTParameters(),
        db,
        ACTOR,
        1,
        clock=clock,
        devices=FakeStation(clock),
        operator=operator,
    )


def _good(request: MeasurementRequest) -> float:
    if request.quantity == "thickness":
        return 0.33
    _, step, _, region = request.key.split("/")
    return GOOD[step][region or "irr"]


async def test_plausible_readings_ask_nothing_more(db: Database) -> None:
    operator = ScriptedOperator(measure_default=_good, answers={"scan/file": "f.stl"})
    assert await _run(db, operator).execute() == "completed"
    assert not [k for k in operator.keys() if k.endswith(("/check", "/reason", "/late"))]


async def test_a_shrunken_swelling_is_questioned_then_measured_again_or_kept(
    db: Database,
) -> None:
    typed: dict[str, list[float]] = {
        "measure/measure_swollen/length/irr": [18.0, 34.0],  # a typo, measured again
        "measure/measure_dried/length/non": [30.0],  # kept: 0.88 of the swollen size
    }

    def reading(request: MeasurementRequest) -> float:
        queue = typed.get(request.key)
        return queue.pop(0) if queue else _good(request)

    operator = ScriptedOperator(
        measure_default=reading,
        answers={
            "measure/measure_swollen/length/irr/check": "measure again",
            "measure/measure_dried/length/non/check": "keep it, with a reason",
            "measure/measure_dried/length/non/reason": "membrane region cut too close to a rod",
            "scan/file": "f.stl",
        },
    )
    run = _run(db, operator)
    assert await run.execute() == "completed"
    checks = [k for k in operator.keys() if k.endswith(("/check", "/reason"))]
    assert checks == [
        "measure/measure_swollen/length/irr/check",
        "measure/measure_dried/length/non/check",
        "measure/measure_dried/length/non/reason",
    ]
    (question,) = [r for r in operator.asked if r.key == checks[0]]
    assert "swelling ratio" in question.text and "0.900" in question.text
    with db.read() as session:
        swollen = session.scalars(
            select(Measurement.value).where(Measurement.step == 2, Measurement.region == "irr")
        ).all()
        dried = session.scalars(
            select(Measurement).where(Measurement.step == 6, Measurement.region == "non")
        ).one()
        override = session.scalars(select(Event).where(Event.kind == "measurement.override")).one()
    assert list(swollen) == [34.0]  # the typo was never stored
    assert dried.value == 30.0 and dried.note == "override: membrane region cut too close to a rod"
    assert override.payload["reason"] == "membrane region cut too close to a rod"
    assert "shrinkage ratio" in override.payload["warning"]


async def test_an_exposure_confirmed_late_needs_a_word(db: Database) -> None:
    clock_box: dict[str, Any] = {}

    async def late(request: Any) -> None:
        await clock_box["clock"].sleep(1290.0)  # the technician came back 21.5 min later

    operator = ScriptedOperator(
        measure_default=_good,
        answers={
            "exposure/end": late,
            "exposure/late": "went to fetch acetone; printer had finished",
            "scan/file": "f.stl",
        },
    )
    run = _run(db, operator)
    clock_box["clock"] = run.clock
    assert await run.execute() == "completed"
    (question,) = [r for r in operator.asked if r.key == "exposure/late"]
    assert "1375.0 s" in question.text and "85 s planned" in question.text
    with db.read() as session:
        flagged = session.scalars(select(Event).where(Event.kind == "exposure.flagged")).one()
        exposure = session.scalars(
            select(Measurement).where(Measurement.quantity == "exposure")
        ).one()
    assert flagged.payload["measured"] == 1375.0 and flagged.payload["planned"] == 85.0
    assert exposure.note == "override: went to fetch acetone; printer had finished"


async def test_a_drying_confirmed_hours_late_needs_a_word(db: Database) -> None:
    clock_box: dict[str, Any] = {}

    async def late(request: Any) -> None:
        await clock_box["clock"].sleep(7.8 * 3600)  # the technician came back the next day

    operator = ScriptedOperator(
        measure_default=_good,
        answers={
            "drying/end": late,
            "drying/late": "weekend; film left on the rack",
            "scan/file": "f.stl",
        },
    )
    run = _run(db, operator)
    clock_box["clock"] = run.clock
    assert await run.execute() == "completed"
    (question,) = [r for r in operator.asked if r.key == "drying/late"]
    assert "31.8 h" in question.text and "24 h planned" in question.text
    with db.read() as session:
        flagged = session.scalars(select(Event).where(Event.kind == "drying.flagged")).one()
    assert flagged.payload["planned"] == 24 * 3600.0
    assert 31.7 * 3600 < flagged.payload["measured"] < 31.9 * 3600
    assert flagged.payload["reason"] == "weekend; film left on the rack"
