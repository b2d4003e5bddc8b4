"""The engine on a small protocol: exact events, crash-resume, pause, abort, faults,
interrupted irreversible steps and suspenders — no app, no hardware."""

from __future__ import annotations

import asyncio
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel, Field
from sqlalchemy import select

from pmt_lab.clock import VirtualClock
from pmt_lab.config import load_settings
from pmt_lab.db import Database, open_database
from pmt_lab.db.models import Event, Measurement, Run, Sample
from pmt_lab.db.repository import Actor, create_batch, create_samples
from pmt_lab.protocols.engine import ProtocolDefinition, ProtocolRun, Step, StepContext
from pmt_lab.protocols.operator import MeasurementRequest, OperatorDeclined, ScriptedOperator

ACTOR = Actor("ada", "bench-1")


class Params(BaseModel):
    wash: float = Field(default=60.0, gt=0, le=3600)
    weighings: int = Field(default=3, ge=1, le=10)


class Crash(BaseException):
    """Stands for SIGKILL: nothing in the engine may handle it."""


class FakeDevices:
    def __init__(self) -> None:
        self.safe_calls = 0
        self.lamp_on = False
        self.fail_next = 0

    async def safe_state(self) -> None:
        self.safe_calls += 1
        self.lamp_on = False


class Weigh(Step):
    name = "weigh"
    title = "Weigh the film"

    async def run(self, ctx: StepContext) -> None:
        params: Params = ctx.params  # type: ignore[assignment]
        while len(ctx.data.get("masses", [])) < params.weighings:
            n = len(ctx.data.get("masses", []))
            request = MeasurementRequest(f"weigh/{n}", "Weigh", "mass", "g", 0.0, 100.0, "non")
            value = await ctx.ask(ctx.operator.measure(request))
            from pmt_lab.protocols.recorder import MeasurementRecord

            await ctx.record(
                MeasurementRecord(2, "mass", value, "g", "non", "balance"),
                masses=[*ctx.data.get("masses", []), value],
            )
            await ctx.wait(1800, label="interval", key=f"interval{n}", tick=600)


class Wash(Step):
    name = "wash"
    title = "Acetone wash"

    async def run(self, ctx: StepContext) -> None:
        params: Params = ctx.params  # type: ignore[assignment]
        await ctx.confirm("wash/start", "Put the film in acetone")
        await ctx.wait(params.wash, label="wash", key="washed_s", tick=5.0)


class Cure(Step):
    name = "cure"
    title = "Post-cure"
    repeatable = False
    hazard = "UV"

    async def run(self, ctx: StepContext) -> None:
        devices: FakeDevices = ctx.devices  # type: ignore[assignment]
        if devices.fail_next:
            devices.fail_next -= 1
            raise OSError("lamp controller lost")
        await ctx.mark_irreversible("lamp on")
        devices.lamp_on = True
        await ctx.wait(300, label="cure", key="cured_s", tick=10.0, pausable=False)
        devices.lamp_on = False


TOY = ProtocolDefinition("toy", "1", Params, lambda p: [Weigh(), Wash(), Cure()])


@pytest.fixture
def db(tmp_path: Path) -> Database:
    database = open_database(
        load_settings(overrides={"database.url": f"sqlite:///{tmp_path / 'st.sqlite'}"}).settings
    )
    with database.write() as session:
        batch = create_batch(session, ACTOR, "B")
        create_samples(session, ACTOR, batch, ["S1"])
    return database


def _new_run(
    db: Database,
    operator: ScriptedOperator,
    devices: FakeDevices,
    clock: VirtualClock | None = None,
    **kw: Any,
) -> ProtocolRun:
    return ProtocolRun.create(
        TOY,
        Params(**kw),
        db,
        ACTOR,
        1,
        clock=clock or VirtualClock(),
        devices=devices,
        operator=operator,
        suspend_poll=5.0,
    )


def _events(db: Database, run_id: int) -> list[tuple[str | None, str]]:
    with db.read() as session:
        rows = session.scalars(select(Event).where(Event.run_id == run_id).order_by(Event.id))
        return [(e.step, e.kind) for e in rows]


def _masses(db: Database) -> list[float]:
    with db.read() as session:
        return list(session.scalars(select(Measurement.value).order_by(Measurement.id)))


async def test_exact_event_sequence(db: Database) -> None:
    operator = ScriptedOperator(measure_default=lambda r: 4.0 + int(r.key.split("/")[1]))
    devices = FakeDevices()
    run = _new_run(db, operator, devices, weighings=2)
    assert await run.execute() == "completed"
    assert _events(db, run.run_id) == [
        (None, "devices.safe"),
        (None, "run.started"),
        ("weigh", "step.started"),
        ("weigh", "reading"),
        ("weigh", "reading"),
        ("weigh", "step.completed"),
        ("wash", "step.started"),
        ("wash", "operator.confirmed"),
        ("wash", "step.completed"),
        ("cure", "step.started"),
        ("cure", "step.irreversible"),
        ("cure", "step.completed"),
        (None, "devices.safe"),
        (None, "run.completed"),
    ]
    assert _masses(db) == [4.0, 5.0]
    assert devices.safe_calls == 2 and not devices.lamp_on  # start-up and end
    with db.read() as session:
        row = session.get(Run, run.run_id)
        assert row is not None and row.status == "completed"
        assert row.state["protocol_time"] == 2 * 1800 + 60 + 300
        assert row.state["steps"]["cure"]["data"]["cured_s"] == 300


async def test_crash_anywhere_then_resume_loses_and_duplicates_nothing(db: Database) -> None:
    answers = iter([1.0, 2.0, 3.0])

    def weigh(request: MeasurementRequest) -> float:
        return next(answers)

    calls = {"n": 0}

    def crash_on_second_weighing(request: MeasurementRequest) -> float:
        calls["n"] += 1
        if calls["n"] == 2:
            raise Crash()
        return weigh(request)

    devices = FakeDevices()
    first = _new_run(db, ScriptedOperator(measure_default=crash_on_second_weighing), devices)
    with pytest.raises(Crash):
        await first.execute()
    assert _masses(db) == [1.0]
    resumed = ProtocolRun.open(
        {"toy": TOY},
        first.run_id,
        db,
        ACTOR,
        clock=VirtualClock(),
        devices=devices,
        operator=ScriptedOperator(measure_default=weigh),
    )
    assert resumed.clock.monotonic() == 1800.0  # the virtual clock continues the run's time
    assert await resumed.execute() == "completed"
    assert _masses(db) == [1.0, 2.0, 3.0]
    kinds = [k for _, k in _events(db, first.run_id)]
    assert kinds.count("reading") == 3 and kinds.count("step.completed") == 3
    assert kinds[:6] == [
        "devices.safe",
        "run.started",
        "step.started",
        "reading",
        "devices.safe",
        "run.resumed",
    ]
    assert "step.resumed" in kinds


async def test_interrupted_cure_needs_a_decision(db: Database) -> None:
    devices = FakeDevices()
    seen = {"ticks": 0}

    class CrashingClock(VirtualClock):
        async def sleep(self, seconds: float) -> None:
            if devices.lamp_on:
                seen["ticks"] += 1
                if seen["ticks"] == 3:
                    raise Crash()
            await super().sleep(seconds)

    run = _new_run(
        db,
        ScriptedOperator(measure_default=lambda r: 5.0),
        devices,
        clock=CrashingClock(),
        weighings=1,
    )
    with pytest.raises(Crash):
        await run.execute()
    # After the "kill" the lamp would still be on: start-up puts it off first.
    operator = ScriptedOperator(
        answers={"interrupted/cure": "repeat", "repeat/cure": "lamp lost power mid-cure"}
    )
    resumed = ProtocolRun.open(
        {"toy": TOY},
        run.run_id,
        db,
        ACTOR,
        clock=VirtualClock(),
        devices=devices,
        operator=operator,
    )
    assert await resumed.execute() == "completed"
    assert operator.keys() == ["interrupted/cure", "repeat/cure"]
    kinds = [k for s, k in _events(db, run.run_id) if s == "cure"]
    assert kinds == [
        "step.started",
        "step.irreversible",
        "step.interrupted",
        "operator.chose",
        "operator.entered",
        "step.repeat",
        "step.started",
        "step.irreversible",
        "step.completed",
    ]

    scrapper = _new_run(
        db,
        ScriptedOperator(measure_default=lambda r: 5.0),
        devices,
        clock=CrashingClock(),
        weighings=1,
    )
    seen["ticks"] = 0
    with pytest.raises(Crash):
        await scrapper.execute()
    resumed = ProtocolRun.open(
        {"toy": TOY},
        scrapper.run_id,
        db,
        ACTOR,
        clock=VirtualClock(),
        devices=devices,
        operator=ScriptedOperator(answers={"interrupted/cure": "scrap"}),
    )
    assert await resumed.execute() == "scrapped"
    with db.read() as session:
        row = session.get(Run, scrapper.run_id)
        assert row is not None and row.status == "scrapped"
        sample = session.get(Sample, row.sample_id)
        assert sample is not None and sample.status == "scrapped"


async def test_fault_puts_devices_safe_and_retries(db: Database) -> None:
    devices = FakeDevices()
    devices.fail_next = 1
    operator = ScriptedOperator(measure_default=lambda r: 5.0, answers={"fault/cure": "retry"})
    run = _new_run(db, operator, devices, weighings=1)
    messages: list[str] = []
    run.listeners.append(
        lambda e: messages.append(e.payload.get("message", "")) if e.kind == "status" else None
    )
    assert await run.execute() == "completed"
    assert "OSError: lamp controller lost" in messages
    kinds = [k for s, k in _events(db, run.run_id) if s == "cure"]
    assert kinds == [
        "step.started",
        "step.fault",
        "operator.chose",
        "step.resumed",
        "step.irreversible",
        "step.completed",
    ]
    assert devices.safe_calls == 3  # start-up, fault, end


async def test_abort_after_fault(db: Database) -> None:
    devices = FakeDevices()
    devices.fail_next = 1
    run = _new_run(
        db,
        ScriptedOperator(measure_default=lambda r: 5.0, answers={"fault/cure": "abort"}),
        devices,
        weighings=1,
    )
    assert await run.execute() == "aborted"
    assert _events(db, run.run_id)[-1] == (None, "run.aborted")
    assert not devices.lamp_on


async def test_pause_and_resume_between_ticks(db: Database) -> None:
    devices = FakeDevices()
    run = _new_run(db, ScriptedOperator(measure_default=lambda r: 5.0), devices, weighings=1)
    statuses: list[str] = []

    def listener(event: Any) -> None:
        if event.kind == "progress" and event.step == "wash" and event.payload["done"] == 30:
            run.pause()
        if event.kind == "status":
            statuses.append(event.payload["status"])
            if event.payload["status"] == "paused":
                run.resume()

    run.listeners.append(listener)
    assert await run.execute() == "completed"
    assert statuses == ["running", "paused", "running", "completed"]
    kinds = [k for _, k in _events(db, run.run_id)]
    assert kinds.index("run.paused") < kinds.index("run.resumed")


async def test_abort_during_the_cure_switches_the_lamp_off(db: Database) -> None:
    devices = FakeDevices()
    run = _new_run(db, ScriptedOperator(measure_default=lambda r: 5.0), devices, weighings=1)

    def listener(event: Any) -> None:
        if event.kind == "progress" and event.step == "cure" and event.payload["done"] == 100:
            assert devices.lamp_on
            run.abort("operator pressed abort")

    run.listeners.append(listener)
    assert await run.execute() == "aborted"
    assert not devices.lamp_on
    with db.read() as session:
        row = session.get(Run, run.run_id)
        assert row is not None and row.state["message"] == "operator pressed abort"


async def test_suspender_holds_the_countdown(db: Database) -> None:
    class Unstable:
        name = "balance-stable"

        def __init__(self, clock: VirtualClock) -> None:
            self.clock = clock

        async def check(self) -> str | None:
            return "balance not stable" if 10 <= self.clock.monotonic() < 40 else None

    class Timed(Step):
        name = "timed"

        async def run(self, ctx: StepContext) -> None:
            held = await ctx.wait(60, label="t", key="t", tick=10, suspenders=[Unstable(ctx.clock)])  # type: ignore[arg-type]
            await ctx.checkpoint(held=held)

    proto = ProtocolDefinition("t", "1", Params, lambda p: [Timed()])
    run = ProtocolRun.create(
        proto,
        Params(),
        db,
        ACTOR,
        1,
        clock=VirtualClock(),
        devices=FakeDevices(),
        operator=ScriptedOperator(),
        suspend_poll=5,
    )
    assert await run.execute() == "completed"
    assert run.state.steps["timed"].data["held"] == 30
    assert run.clock.monotonic() == 90
    kinds = [k for _, k in _events(db, run.run_id)]
    assert kinds == [
        "devices.safe",
        "run.started",
        "step.started",
        "run.suspended",
        "run.unsuspended",
        "step.completed",
        "devices.safe",
        "run.completed",
    ]


def test_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match="less than or equal to 3600"):
        Params(wash=7200)


def test_protocols_never_import_textual() -> None:
    code = (
        "import sys, pmt_lab.protocols.engine, pmt_lab.clock, "
        "pmt_lab.protocols.operator, pmt_lab.protocols.recorder\n"
        "import pkgutil, importlib, pmt_lab.protocols as p\n"
        "for m in pkgutil.walk_packages(p.__path__, 'pmt_lab.protocols.'):\n"
        "    importlib.import_module(m.name)\n"
        "assert not any(n == 'textual' or n.startswith('textual.') for n in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


async def test_real_clock_resume_counts_the_time_the_process_was_dead(db: Database) -> None:
    import datetime as dt

    from pmt_lab.clock import SystemClock

    run = _new_run(db, ScriptedOperator(), FakeDevices())
    with db.write() as session:
        row = session.get(Run, run.run_id)
        assert row is not None
        gone = dt.datetime.now(dt.UTC) - dt.timedelta(hours=2)
        row.state = {**row.state, "protocol_time": 100.0, "wall_time": gone.isoformat()}
        row.status = "paused"
    resumed = ProtocolRun.open(
        {"toy": TOY},
        run.run_id,
        db,
        ACTOR,
        clock=SystemClock(),
        devices=FakeDevices(),
        operator=ScriptedOperator(),
    )
    assert 100 + 7200 <= resumed.clock.monotonic() < 100 + 7200 + 60
    resumed.recorder.close()


async def test_scripted_confirmations_can_act_first() -> None:
    from pmt_lab.protocols.operator import Confirmation

    done: list[str] = []

    async def place_film(request: object) -> None:
        done.append("placed")

    def note(request: object) -> None:
        done.append("sync")

    operator = ScriptedOperator(answers={"swelling/blot/*": place_film, "plain": note})
    await operator.confirm(Confirmation("swelling/blot/3", "blot"))
    await operator.confirm(Confirmation("plain", "x"))
    await operator.confirm(Confirmation("other", "y"))
    assert done == ["placed", "sync"]
    assert operator.keys() == ["swelling/blot/3", "plain", "other"]


@pytest.mark.parametrize("where", ["wash", "cure"])
async def test_stop_leaves_the_run_resumable_with_devices_safe(db: Database, where: str) -> None:
    """Closing the station program stops a run, not aborts it: safe, paused, resumable;
    a stopped post-cure (lamp was on) is the operator's decision on resume."""
    devices = FakeDevices()
    clock = VirtualClock()
    run = _new_run(db, ScriptedOperator(measure_default=lambda r: 5.0), devices, clock)
    stop_at = {"wash": 3 * 1800 + 30.0, "cure": 3 * 1800 + 60 + 100.0}[where]

    async def closer() -> None:
        await clock.sleep(stop_at)
        run.stop("the TUI was closed")

    task = asyncio.create_task(closer())
    assert await run.execute() == "paused"
    await task
    assert devices.lamp_on is False
    kinds = [kind for _, kind in _events(db, run.run_id)]
    assert kinds[-2:] == ["devices.safe", "run.stopped"] and "run.aborted" not in kinds
    with db.read() as session:
        row = session.get(Run, run.run_id)
        assert row is not None and row.status == "paused"
        assert "resume to go on" in (row.state or {}).get("message", "")
    operator = ScriptedOperator(
        measure_default=lambda r: 5.0, answers={"interrupted/*": "repeat", "repeat/*": "stopped"}
    )
    resumed = ProtocolRun.open(
        {"toy": TOY},
        run.run_id,
        db,
        ACTOR,
        clock=VirtualClock(),
        devices=devices,
        operator=operator,
    )
    assert await resumed.execute() == "completed"
    asked = operator.keys()
    assert ("interrupted/cure" in asked) == (where == "cure")
    assert len(_masses(db)) == 3  # nothing weighed twice


async def test_a_put_off_fault_decision_stops_the_run_resumably(db: Database) -> None:
    """A fault's retry-or-abort is the operator's: declining it decides nothing."""
    devices = FakeDevices()
    devices.fail_next = 1

    def put_off(request: Any) -> str:
        raise OperatorDeclined("not now")

    operator = ScriptedOperator(measure_default=lambda r: 5.0, answers={"fault/*": put_off})
    run = _new_run(db, operator, devices)
    assert await run.execute() == "paused"
    kinds = [kind for _, kind in _events(db, run.run_id)]
    assert "step.fault" in kinds and kinds[-2:] == ["devices.safe", "run.stopped"]
    assert devices.lamp_on is False


def _faults_and_stops(db: Database, run_id: int) -> tuple[int, list[str]]:
    with db.read() as session:
        events = list(session.scalars(select(Event).where(Event.run_id == run_id)))
    faults = sum(e.kind == "step.fault" for e in events)
    return faults, [str(e.payload.get("reason")) for e in events if e.kind == "run.stopped"]


async def test_a_step_that_always_faults_stops_the_run_paused_after_the_limit(
    db: Database,
) -> None:
    """The scripted operator answers every fault with 'retry': without a limit the run
    retried for ever (virtual time standing still, 450 events/s into the log)."""
    devices = FakeDevices()
    devices.fail_next = 10**9  # never cleared
    run = _new_run(db, ScriptedOperator(measure_default=lambda r: 5.0), devices, weighings=1)
    assert run.max_faults == 3
    assert await asyncio.wait_for(run.execute(), timeout=30) == "paused"
    faults, stops = _faults_and_stops(db, run.run_id)
    assert faults == 3
    assert len(stops) == 1
    assert "cure faulted 3 times in a row (limit 3)" in stops[0]
    assert "OSError: lamp controller lost" in stops[0]
    assert len(_events(db, run.run_id)) < 40
    assert not devices.lamp_on and run.status == "paused"
    with db.read() as session:
        row = session.get(Run, run.run_id)
        assert row is not None and row.status == "paused"


async def test_killed_then_resumed_with_an_always_faulting_step_ends_paused(
    db: Database,
) -> None:
    """Killed mid-run, resumed into a step whose fault is never cleared: each resume
    tries the limit's number of times, then stops paused with the reason — a bounded
    number of events per resume, however often it is resumed."""
    devices = FakeDevices()

    def crash_on_first_wash(request: Any) -> None:
        raise Crash()

    first = _new_run(
        db,
        ScriptedOperator(
            measure_default=lambda r: 5.0, answers={"wash/start": crash_on_first_wash}
        ),
        devices,
        weighings=1,
    )
    with pytest.raises(Crash):
        await first.execute()
    devices.fail_next = 10**9
    counts = []
    for resume in range(3):
        resumed = ProtocolRun.open(
            {"toy": TOY},
            first.run_id,
            db,
            ACTOR,
            clock=VirtualClock(),
            devices=devices,
            operator=ScriptedOperator(measure_default=lambda r: 5.0),
            max_faults=2,
        )
        assert await asyncio.wait_for(resumed.execute(), timeout=30) == "paused"
        faults, stops = _faults_and_stops(db, first.run_id)
        assert faults == 2 * (resume + 1)
        assert len(stops) == resume + 1
        assert "cure faulted 2 times in a row (limit 2)" in stops[-1]
        counts.append(len(_events(db, first.run_id)))
    # the same, bounded number of events per resume
    assert counts[2] - counts[1] == counts[1] - counts[0] < 20
    with pytest.raises(ValueError, match="max_faults"):
        _ = ProtocolRun.open(
            {"toy": TOY},
            first.run_id,
            db,
            ACTOR,
            clock=VirtualClock(),
            devices=devices,
            operator=ScriptedOperator(),
            max_faults=0,
        )
