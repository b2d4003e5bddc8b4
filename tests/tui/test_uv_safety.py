"""UV safety at the keyboard: F5, F8, q and a device fault during the post-cure or the LCD
exposure switch the source off at once — the lamp simulator's own log shows it off from
the moment the run pauses — record the interrupted dose, and resuming asks repeat or
scrap. Pilot, simulated station, virtual clock held still mid-phase."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import Any

from sqlalchemy import select

from pmt_lab.clock import VirtualClock
from pmt_lab.db import Database
from pmt_lab.db.models import Event, Run
from pmt_lab.protocols.pmt import PMT_PROTOCOL
from pmt_lab.protocols.recorder import RunState
from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.dialogs import ChoiceDialog, ConfirmDialog, PickDialog, TextDialog, YesNoDialog
from tests.tui.conftest import ACTOR, EPOCH, FAST
from tests.tui.test_run import dialog, wait_for


def seed_run(db: Database, upto: str, sample_id: int = 1) -> int:
    """A stopped run of sample ``sample_id`` whose steps before ``upto`` are done."""
    state = RunState()
    for step in PMT_PROTOCOL.steps(FAST):
        if step.name == upto:
            break
        done = state.step(step.name)
        done.status, done.attempts, done.started_at, done.finished_at = "done", 1, 0.0, 0.0
    state.step("swelling").data = {"immersed_at": 0.0, "weighings": []}
    with db.write() as session:
        run = Run(
            protocol="pmt",
            protocol_version="1",
            sample_id=sample_id,
            operator=ACTOR.operator,
            station=ACTOR.station,
            status="paused",
            current_step=upto,
            started_at=EPOCH,
            updated_at=EPOCH,
            parameters=FAST.model_dump(mode="json"),
            state=state.model_dump(mode="json"),
        )
        session.add(run)
        session.flush()
        return run.id


@contextlib.asynccontextmanager
async def time_held(clock: VirtualClock) -> AsyncIterator[None]:
    """Hold the virtual clock still (a busy actor), as a long phase is at the bench."""
    release = asyncio.Event()
    holder = asyncio.create_task(release.wait())
    clock.register(holder)
    try:
        yield
    finally:
        release.set()
        await holder


def kinds(db: Database, run_id: int, step: str | None = None) -> list[str]:
    with db.read() as session:
        query = select(Event.kind).where(Event.run_id == run_id).order_by(Event.id)
        if step is not None:
            query = query.where(Event.step == step)
        return list(session.scalars(query))


def interrupted(db: Database, run_id: int) -> dict[str, Any]:
    with db.read() as session:
        (event,) = session.scalars(
            select(Event).where(Event.run_id == run_id, Event.kind == "uv.interrupted")
        ).all()
        return dict(event.payload)


async def to_lamp_on(pilot: Any, app: PmtLabApp, bench: Any, upto: str = "postcure") -> int:
    """Resume a run seeded at ``upto``; confirm until the UV source is on, time held."""
    run_id = seed_run(bench.context.db, upto)
    await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the resume offer")
    await pilot.press("enter")
    first = "postcure/place" if upto == "postcure" else "exposure/start"
    await wait_for(pilot, lambda: getattr(dialog(app), "key", "") == first, first)
    return run_id


def lamp_lit(app: PmtLabApp) -> bool:
    assert app.station is not None and app.station.bench is not None
    return app.station.bench.lamp_sim.output_on


def lamp_log(app: PmtLabApp) -> list[tuple[float, bool]]:
    assert app.station is not None and app.station.bench is not None
    return list(app.station.bench.lamp_sim.output_log)


async def test_f5_mid_postcure_switches_the_lamp_off_at_once(app: PmtLabApp, bench: Any) -> None:
    async with app.run_test(size=(100, 32)) as pilot:
        run_id = await to_lamp_on(pilot, app, bench)
        async with time_held(bench.clock):
            await pilot.press("enter")  # film under the lamp: lamp on
            await wait_for(pilot, lambda: "LAMP UV ON" in app.uv, "the lamp banner")
            assert lamp_lit(app)
            on_at = bench.clock.monotonic()
            await pilot.press("f5")
            await wait_for(pilot, lambda: app.model.status == "paused", "the pause")
            # off at once: same protocol instant, the lamp's own log says so
            assert lamp_log(app) == [(on_at, True), (on_at, False)]
            assert not lamp_lit(app) and app.uv == ""
            assert "UV source is off" in app.model.message
        assert app.model.status == "paused"
        await pilot.pause()
        assert not lamp_lit(app)  # still off while paused
        await pilot.press("f5")  # resume: repeat or scrap?
        await wait_for(pilot, lambda: isinstance(dialog(app), ChoiceDialog), "the decision")
        assert dialog(app).key == "interrupted/postcure"
        await pilot.press("1")  # repeat
        await wait_for(pilot, lambda: isinstance(dialog(app), TextDialog), "the reason")
        await pilot.press(*"paused", "enter")
        await wait_for(pilot, lambda: getattr(dialog(app), "key", "") == "postcure/place", "again")
        await app.close_station()
    payload = interrupted(bench.context.db, run_id)
    assert payload["why"] == "paused by the operator" and payload["lamp_off_verified"] is True
    steps = kinds(bench.context.db, run_id, "postcure")
    assert steps[steps.index("uv.interrupted") :][:6] == [
        "uv.interrupted",
        "run.paused",
        "step.interrupted",
        "operator.chose",
        "operator.entered",
        "step.repeat",
    ]


async def test_quit_mid_postcure_turns_the_lamp_off_and_resume_asks(
    app: PmtLabApp, bench: Any
) -> None:
    async with app.run_test(size=(100, 32)) as pilot:
        run_id = await to_lamp_on(pilot, app, bench)
        async with time_held(bench.clock):
            await pilot.press("enter")
            await wait_for(pilot, lambda: "LAMP UV ON" in app.uv, "the lamp banner")
            assert app.station is not None and app.station.bench is not None
            lamp = app.station.bench.lamp_sim
            await pilot.press("q")
            await wait_for(pilot, lambda: isinstance(app.screen, YesNoDialog), "quit?")
            await pilot.press("y")
            await wait_for(pilot, lambda: app.model.status == "paused", "the stop")
            log = lamp.output_log
            assert [on for _, on in log] == [True, False] and log[0][0] == log[1][0]
        await wait_for(pilot, lambda: not app.is_running, "the exit", limit=10)
    assert interrupted(bench.context.db, run_id)["why"] == "stopped or aborted"
    assert kinds(bench.context.db, run_id)[-2:] == ["devices.safe", "run.stopped"]

    again = PmtLabApp(bench.context)
    async with again.run_test(size=(100, 32)) as pilot:
        await wait_for(pilot, lambda: isinstance(again.screen, PickDialog), "the resume offer")
        await pilot.press("enter")
        await wait_for(pilot, lambda: isinstance(dialog(again), ChoiceDialog), "the decision")
        assert dialog(again).key == "interrupted/postcure"
        assert again.station is not None and again.station.bench is not None
        assert not again.station.bench.lamp_sim.output_on
        await pilot.press("2")  # scrap
        await wait_for(pilot, lambda: again.model.status == "scrapped", "the scrap")
        await again.close_station()


async def test_f8_mid_postcure_aborts_with_the_lamp_off(app: PmtLabApp, bench: Any) -> None:
    async with app.run_test(size=(100, 32)) as pilot:
        run_id = await to_lamp_on(pilot, app, bench)
        async with time_held(bench.clock):
            await pilot.press("enter")
            await wait_for(pilot, lambda: "LAMP UV ON" in app.uv, "the lamp banner")
            await pilot.press("f8")
            await wait_for(pilot, lambda: isinstance(app.screen, YesNoDialog), "abort?")
            await pilot.press("y")
            await wait_for(pilot, lambda: app.model.status == "aborted", "the abort")
            assert [on for _, on in lamp_log(app)] == [True, False]
            assert app.uv == ""
        await app.close_station()
    assert interrupted(bench.context.db, run_id)["lamp_off_verified"] is True


async def test_fault_mid_postcure_the_lamp_is_off_while_the_dialog_asks(
    app: PmtLabApp, bench: Any
) -> None:
    async with app.run_test(size=(100, 32)) as pilot:
        run_id = await to_lamp_on(pilot, app, bench)
        async with time_held(bench.clock):
            await pilot.press("enter")
            await wait_for(pilot, lambda: "LAMP UV ON" in app.uv, "the lamp banner")
            assert app.station is not None
            radiometer = app.station.radiometer

            async def pulled() -> float:
                raise OSError("radiometer cable pulled")

            radiometer.irradiance = pulled  # type: ignore[method-assign]
        await wait_for(pilot, lambda: isinstance(dialog(app), ChoiceDialog), "the fault")
        assert dialog(app).key == "fault/postcure"
        assert [on for _, on in lamp_log(app)] == [True, False]
        await wait_for(pilot, lambda: app.model.status == "paused", "the paused status")
        assert app.uv == ""
        await pilot.press("2")  # abort
        await wait_for(pilot, lambda: app.model.status == "aborted", "the abort")
        await app.close_station()
    assert interrupted(bench.context.db, run_id)["why"] == "OSError: radiometer cable pulled"


async def test_f5_mid_exposure_asks_for_the_print_to_be_stopped(app: PmtLabApp, bench: Any) -> None:
    async with app.run_test(size=(100, 32)) as pilot:
        run_id = await to_lamp_on(pilot, app, bench, upto="exposure")
        assert app.station is not None and app.station.bench is not None
        printer = app.station.bench.printer_sim
        assert printer is not None
        async with time_held(bench.clock):
            await pilot.press("enter")  # Print pressed
            await wait_for(pilot, lambda: printer.lit.is_set(), "the LCD")
            await wait_for(pilot, lambda: "PRINTER UV ON" in app.uv, "the printer banner")
            await pilot.press("f5")
            await wait_for(
                pilot, lambda: getattr(dialog(app), "key", "") == "exposure/stop", "stop it"
            )
            assert isinstance(dialog(app), ConfirmDialog) and dialog(app).has_class("hazard")
            assert app.model.status != "paused"  # not paused before the LCD is dark
            await pilot.press("enter")  # stopped on the touchscreen (the hands tap Stop)
            await wait_for(pilot, lambda: app.model.status == "paused", "the pause")
            assert not printer.lit.is_set() and len(printer.stopped) == 1
            assert app.uv == ""
        await app.close_station()
    payload = interrupted(bench.context.db, run_id)
    assert payload["lcd_dark_confirmed"] is True and payload["printer_stopped"] is False
    assert payload["exposed_s"] == 0.0  # time was held: the stop came in the same instant


async def test_f8_mid_exposure_aborts_and_asks_for_the_lcd_to_be_checked(
    app: PmtLabApp, bench: Any
) -> None:
    async with app.run_test(size=(100, 32)) as pilot:
        run_id = await to_lamp_on(pilot, app, bench, upto="exposure")
        async with time_held(bench.clock):
            await pilot.press("enter")  # Print pressed
            await wait_for(pilot, lambda: "PRINTER UV ON" in app.uv, "the printer banner")
            await pilot.press("f8")
            await wait_for(pilot, lambda: isinstance(app.screen, YesNoDialog), "abort?")
            await pilot.press("y")
            await wait_for(pilot, lambda: app.model.status == "aborted", "the abort")
            # the station cannot stop the printer: the technician is asked to look
            await wait_for(
                pilot,
                lambda: getattr(app.screen, "key", "") == "exposure/dark-after-abort",
                "the LCD check",
            )
            assert "RUN ENDED DURING THE EXPOSURE" in app.uv
            await pilot.press("enter")
            await wait_for(pilot, lambda: app.uv == "", "the banner to go")
        await app.close_station()
    payload = interrupted(bench.context.db, run_id)
    assert payload["why"] == "stopped or aborted" and payload["lcd_dark_confirmed"] is False
