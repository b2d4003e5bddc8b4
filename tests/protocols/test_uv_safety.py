"""UV safety of the PMT protocol: a pause, stop, abort or fault during the LCD exposure or
the post-cure switches the source off at once (verified), records the interrupted dose, and
the repeat-or-scrap decision follows on resume; the lamp is never on while the run is
paused. Fake devices on a virtual clock, no app."""

from __future__ import annotations

from typing import Any

import pytest
from sqlalchemy import select

from pmt_lab.clock import VirtualClock
from pmt_lab.db import Database
from pmt_lab.db.models import Event, Measurement, Run
from pmt_lab.protocols.engine import EngineEvent, ProtocolRun
from pmt_lab.protocols.operator import Request, ScriptedOperator
from pmt_lab.protocols.pmt import PMT_PROTOCOL, PMTParameters
from tests.protocols.test_pmt import ACTOR, FakeLamp, FakeStation, _lengths, db

__all__ = ["db"]

REPEAT = {"interrupted/*": "repeat", "repeat/*": "cut short at the bench", "scan/file": "f.stl"}


class TimedLamp(FakeLamp):
    """The fake lamp with the time of every switch (what the simulator's log holds)."""

    def __init__(self, clock: VirtualClock) -> None:
        super().__init__()
        self.clock = clock
        self.log: list[tuple[float, bool]] = []

    async def switch_on(self) -> None:
        await super().switch_on()
        self.log.append((self.clock.monotonic(), True))

    async def switch_off(self) -> None:
        if self.on:
            self.log.append((self.clock.monotonic(), False))
        await super().switch_off()


class Bench:
    """A fake station whose printer can be lit and stopped by the (scripted) technician."""

    def __init__(self) -> None:
        self.clock = VirtualClock()
        self.station = FakeStation(self.clock)
        self.lamp = TimedLamp(self.clock)
        self.station.lamp = self.lamp
        self.station.radiometer.lamp = self.lamp
        self.lcd_lit = False
        self.lcd_log: list[tuple[float, bool]] = []
        self.statuses: list[tuple[float, str]] = []

        async def stop_exposure() -> bool:
            return False  # a USB-stick printer: the person stops it

        self.station.printer.stop_exposure = stop_exposure  # type: ignore[attr-defined]

    def lcd(self, on: bool) -> None:
        self.lcd_lit = on
        self.lcd_log.append((self.clock.monotonic(), on))

    def operator(self, **answers: Any) -> ScriptedOperator:
        def press_print(request: Request) -> None:
            self.lcd(True)

        def dark(request: Request) -> None:
            self.lcd(False)

        return ScriptedOperator(
            measure_default=_lengths,
            answers={
                "exposure/start": press_print,
                "exposure/end": dark,
                "exposure/stop": dark,
                **REPEAT,
                **answers,
            },
        )

    def listen(self, run: ProtocolRun, act: Any) -> None:
        def listener(event: EngineEvent) -> None:
            if event.kind == "status":
                self.statuses.append((event.protocol_time, event.payload["status"]))
            act(run, event)

        run.listeners.append(listener)

    def paused_spans(self) -> list[tuple[float, float]]:
        spans, start = [], None
        for t, status in self.statuses:
            if status == "paused" and start is None:
                start = t
            elif status != "paused" and start is not None:
                spans.append((start, t))
                start = None
        if start is not None:
            spans.append((start, float("inf")))
        return spans

    def never_on_while_paused(self, log: list[tuple[float, bool]]) -> None:
        """No on-interval of ``log`` overlaps a paused span."""
        on_spans, since = [], None
        for t, on in log:
            if on and since is None:
                since = t
            elif not on and since is not None:
                on_spans.append((since, t))
                since = None
        assert since is None, "the source was left on"
        for a, b in on_spans:
            for p, q in self.paused_spans():
                assert b <= p or a >= q, f"source on {a}–{b} s while paused {p}–{q} s"


def _new(bench: Bench, db: Database, operator: ScriptedOperator) -> ProtocolRun:
    return ProtocolRun.create(
        PMT_PROTOCOL,
        PMTParameters(),
        db,
        ACTOR,
        1,
        clock=bench.clock,
        devices=bench.station,
        operator=operator,
    )


def _step_events(db: Database, run_id: int, step: str) -> list[Event]:
    with db.read() as session:
        return list(
            session.scalars(
                select(Event).where(Event.run_id == run_id, Event.step == step).order_by(Event.id)
            )
        )


def _doses(db: Database, run_id: int) -> list[tuple[float, str]]:
    with db.read() as session:
        rows = session.scalars(
            select(Measurement)
            .where(Measurement.run_id == run_id, Measurement.quantity == "dose")
            .order_by(Measurement.id)
        )
        return [(round(m.value, 9), m.note) for m in rows]


def _at_progress(step: str, done: float, action: Any) -> Any:
    fired = {"done": False}

    def act(run: ProtocolRun, event: EngineEvent) -> None:
        if (
            not fired["done"]
            and event.kind == "progress"
            and event.step == step
            and event.payload["done"] >= done
        ):
            fired["done"] = True
            action(run)

    return act


async def test_pause_mid_postcure_switches_the_lamp_off_at_once(db: Database) -> None:
    bench = Bench()
    pause_at: list[float] = []

    def pause(run: ProtocolRun) -> None:
        pause_at.append(bench.clock.monotonic())
        assert bench.lamp.on
        run.pause()

    act = _at_progress("postcure", 100.0, pause)

    def act_and_resume(run: ProtocolRun, event: EngineEvent) -> None:
        act(run, event)
        if event.kind == "status" and event.payload["status"] == "paused":
            assert not bench.lamp.on, "paused with the lamp on"
            bench.clock.advance(600.0)  # ten minutes paused at the bench
            run.resume()

    operator = bench.operator()
    run = _new(bench, db, operator)
    bench.listen(run, act_and_resume)
    assert await run.execute() == "completed"

    # off in the same protocol instant as the pause (before the next 10 s tick)
    assert bench.lamp.log[1] == (pause_at[0], False)
    bench.never_on_while_paused(bench.lamp.log)
    kinds = [e.kind for e in _step_events(db, run.run_id, "postcure")]
    assert kinds[: kinds.index("step.repeat") + 1] == [
        "step.started",
        "operator.confirmed",
        "step.irreversible",
        "lamp.on",
        *["irradiance"] * 10,
        "uv.interrupted",
        "run.paused",
        "step.interrupted",
        "operator.chose",
        "operator.entered",
        "step.repeat",
    ]
    (cut,) = [e for e in _step_events(db, run.run_id, "postcure") if e.kind == "uv.interrupted"]
    assert cut.payload["why"] == "paused by the operator"
    assert cut.payload["lamp_off_verified"] is True
    assert cut.payload["cured_s"] == 100.0 and cut.payload["dose_j"] == pytest.approx(2.0)
    assert _doses(db, run.run_id) == [
        (2.0, "interrupted (paused by the operator)"),
        (6.0, "attempt 2; 8.000 J/cm² over 2 attempts"),  # the film took both
    ]
    keys = operator.keys()
    assert keys.count("postcure/place") == 2
    assert keys.index("interrupted/postcure") < len(keys) - keys[::-1].index("postcure/place") - 1


async def test_pause_mid_exposure_has_the_lcd_stopped_then_asks(db: Database) -> None:
    bench = Bench()

    def act(run: ProtocolRun, event: EngineEvent) -> None:
        _pause(run, event)
        if event.kind == "status" and event.payload["status"] == "paused":
            assert not bench.lcd_lit, "paused with the LCD lit"
            run.resume()

    _pause = _at_progress("exposure", 40.0, lambda run: run.pause())
    operator = bench.operator()
    run = _new(bench, db, operator)
    bench.listen(run, act)
    assert await run.execute() == "completed"
    bench.never_on_while_paused(bench.lcd_log)
    events = _step_events(db, run.run_id, "exposure")
    (cut,) = [e for e in events if e.kind == "uv.interrupted"]
    assert cut.payload["exposed_s"] == 40.0 and cut.payload["lcd_dark_confirmed"] is True
    assert cut.payload["printer_stopped"] is False
    keys = operator.keys()
    stop = keys.index("exposure/stop")
    assert keys[stop : stop + 3] == ["exposure/stop", "interrupted/exposure", "repeat/exposure"]
    assert keys.count("exposure/start") == 2
    assert bench.station.printer.delivered == [85.0, 85.0]  # the job is delivered again
    with db.read() as session:
        exposures = session.scalars(
            select(Measurement)
            .where(Measurement.run_id == run.run_id, Measurement.quantity == "exposure")
            .order_by(Measurement.id)
        ).all()
    assert [(m.value, m.note) for m in exposures] == [
        (40.0, "interrupted (paused by the operator)"),
        (85.0, ""),
    ]


@pytest.mark.parametrize("phase", ["postcure", "exposure"])
@pytest.mark.parametrize("how", ["stop", "abort"])
async def test_stop_or_abort_mid_uv_puts_the_source_off_and_records_it(
    db: Database, phase: str, how: str
) -> None:
    bench = Bench()

    def end(run: ProtocolRun) -> None:
        if how == "stop":
            run.stop("the TUI was closed")
        else:
            run.abort("operator pressed abort")

    operator = bench.operator()
    run = _new(bench, db, operator)
    bench.listen(run, _at_progress(phase, 50.0, end))
    status = await run.execute()
    assert status == ("paused" if how == "stop" else "aborted")
    assert not bench.lamp.on
    (cut,) = [e for e in _step_events(db, run.run_id, phase) if e.kind == "uv.interrupted"]
    assert cut.payload["why"] == "stopped or aborted"
    if phase == "postcure":
        assert cut.payload["dose_j"] == pytest.approx(1.0)
        assert _doses(db, run.run_id) == [(1.0, "interrupted (stopped or aborted)")]
    else:
        # nobody may be there to answer (a program exiting): not asked, not confirmed
        assert cut.payload["exposed_s"] == 50.0 and "exposure/stop" not in operator.keys()
        assert cut.payload["lcd_dark_confirmed"] is False
    if how == "abort":
        return
    resumed_operator = bench.operator()
    resumed = ProtocolRun.open(
        {"pmt": PMT_PROTOCOL},
        run.run_id,
        db,
        ACTOR,
        clock=VirtualClock(start=bench.clock.monotonic()),
        devices=bench.station,
        operator=resumed_operator,
    )
    assert await resumed.execute() == "completed"
    assert resumed_operator.keys()[:2] == [f"interrupted/{phase}", f"repeat/{phase}"]


async def test_fault_mid_postcure_records_the_dose_and_the_lamp_is_off(db: Database) -> None:
    bench = Bench()
    radiometer = bench.station.radiometer
    read = radiometer.irradiance
    calls = {"n": 0}

    async def failing() -> float:
        calls["n"] += 1
        if calls["n"] == 6:
            assert bench.lamp.on
            raise OSError("radiometer cable pulled")
        return await read()

    radiometer.irradiance = failing  # type: ignore[method-assign]
    operator = bench.operator(**{"fault/postcure": "retry"})
    run = _new(bench, db, operator)
    bench.listen(run, lambda r, e: None)
    assert await run.execute() == "completed"
    bench.never_on_while_paused(bench.lamp.log)
    kinds = [e.kind for e in _step_events(db, run.run_id, "postcure")]
    cut = kinds.index("uv.interrupted")
    assert kinds[cut : cut + 4] == [
        "uv.interrupted",
        "step.fault",
        "operator.chose",
        "step.interrupted",
    ]
    (event,) = [e for e in _step_events(db, run.run_id, "postcure") if e.kind == "uv.interrupted"]
    assert event.payload["why"] == "OSError: radiometer cable pulled"
    assert event.payload["cured_s"] == 50.0
    with db.read() as session:
        row = session.get(Run, run.run_id)
        assert row is not None and row.status == "completed"


async def test_a_repeated_postcure_reports_every_attempts_dose_and_the_total(
    db: Database,
) -> None:
    """Attempt 1 is cut short by a fault at 50 s and repeated: the final record names both
    attempts' doses and their sum, not only the last attempt's."""
    bench = Bench()
    radiometer = bench.station.radiometer
    read = radiometer.irradiance
    calls = {"n": 0}

    async def failing() -> float:
        calls["n"] += 1
        if calls["n"] == 6:
            raise OSError("radiometer cable pulled")
        return await read()

    radiometer.irradiance = failing  # type: ignore[method-assign]
    run = _new(bench, db, bench.operator(**{"fault/postcure": "retry"}))
    bench.listen(run, lambda r, e: None)
    assert await run.execute() == "completed"
    events = _step_events(db, run.run_id, "postcure")
    (cut,) = [e for e in events if e.kind == "uv.interrupted"]
    first_j = float(cut.payload["dose_j"])
    doses = [e for e in events if e.kind == "dose"]
    last_j = float(doses[-1].payload["value"])
    assert first_j > 0 and last_j > first_j  # the repeat cured the full time
    (total,) = [e for e in events if e.kind == "postcure.total"]
    assert total.payload["attempt_doses_j"] == pytest.approx([first_j, last_j])
    assert total.payload["total_dose_j"] == pytest.approx(first_j + last_j)
    with db.read() as session:
        row = session.get(Run, run.run_id)
        assert row is not None
        data = row.state["steps"]["postcure"]["data"]
        assert data["attempt_doses_j"] == pytest.approx([first_j, last_j])
        assert data["total_dose_j"] == pytest.approx(first_j + last_j)
        final = session.scalars(
            select(Measurement)
            .where(Measurement.run_id == run.run_id, Measurement.quantity == "dose")
            .order_by(Measurement.id)
        ).all()[-1]
        assert "over 2 attempts" in final.note
