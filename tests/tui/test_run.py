"""A whole PMT protocol through the TUI: Pilot at the keyboard, simulated station on the
virtual clock; prompts answered, measurements typed (one refused), pause/resume and an
abort; the UV banner seen on and off."""

from __future__ import annotations

import asyncio
from typing import Any

from sqlalchemy import select

from pmt_lab.db.models import Event, Measurement, Run
from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.dialogs import (
    ChoiceDialog,
    ConfirmDialog,
    FormDialog,
    MeasureDialog,
    PickDialog,
    TextDialog,
    YesNoDialog,
)
from pmt_lab.tui.messages import HazardChanged

#: What the technician reads off the caliper (mm) at each measuring step.
LENGTHS: dict[str, float | dict[str, float]] = {
    "measure_initial": 20.0,
    "measure_swollen": 34.0,
    "sandwich": 33.9,
    "measure_exposed": 33.6,
    "measure_washed": 31.0,
    "measure_dried": {"irr": 32.7, "non": 21.9},  # shrinkage 0.962 and 0.644
}


def length(step: str, region: str | None) -> float:
    value = LENGTHS[step]
    return value[region or "irr"] if isinstance(value, dict) else value


async def wait_for(pilot: Any, condition: Any, what: str, limit: float = 20.0) -> None:
    """Let the app run until ``condition()`` holds (wall-time bound, not a sleep on it)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + limit
    while not condition():
        if loop.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}; screen {pilot.app.screen!r}")
        await pilot.pause(0.01)


def dialog(app: PmtLabApp) -> Any:
    screen = app.screen
    return screen if getattr(screen, "key", "") else None


async def accept_parameters(pilot: Any, app: PmtLabApp) -> None:
    """New run's parameter form: take what it offers."""
    await wait_for(pilot, lambda: isinstance(app.screen, FormDialog), "the run parameters")
    await pilot.press("enter")


async def type_text(pilot: Any, text: str) -> None:
    await pilot.press(*("full_stop" if c == "." else c for c in text))


async def test_whole_protocol_through_the_tui(app: PmtLabApp, bench: Any) -> None:
    hazards: list[str] = []

    def hook(message: Any) -> None:
        if isinstance(message, HazardChanged):
            hazards.append(message.text)

    async with app.run_test(size=(100, 32), message_hook=hook) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        assert app.station is not None and app.station.simulated
        await pilot.press("n")
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the sample list")
        await pilot.press("enter")  # PF-01-01, the one with the dome design
        await accept_parameters(pilot, app)
        await wait_for(pilot, lambda: app.active_run is not None, "the run")
        refused = paused = False
        seen: list[str] = []
        while app.run_active():
            await wait_for(
                pilot, lambda: dialog(app) is not None or not app.run_active(), "a prompt"
            )
            d = dialog(app)
            if d is None:
                break
            seen.append(d.key)
            if isinstance(d, MeasureDialog):
                step = d.key.split("/")[1]
                value = (
                    0.48 if d.request.quantity == "thickness" else length(step, d.request.region)
                )
                if not refused:
                    await type_text(pilot, "250")  # out of range: refused, dialog stays
                    await pilot.press("enter")
                    await pilot.pause()
                    assert "outside the allowed range" in str(d.query_one("#dialog-error").render())
                    assert app.screen is d
                    await pilot.press(*["backspace"] * 3)
                    refused = True
                await type_text(pilot, f"{value:g}")
                await pilot.press("enter")
            elif isinstance(d, ConfirmDialog):
                if d.key == "wash/start" and not paused:
                    await pilot.press("f5")  # pause: takes effect once this prompt is answered
                    await pilot.press("enter")
                    await wait_for(pilot, lambda: app.model.status == "paused", "the pause")
                    assert app.active_run is not None and app.active_run.status == "paused"
                    await pilot.pause()
                    assert dialog(app) is None  # nothing goes on while paused
                    await pilot.press("f5")
                    await wait_for(pilot, lambda: app.model.status == "running", "the resume")
                    paused = True
                    continue
                if d.key == "exposure/end":
                    assert "PRINTER UV ON" in app.uv
                    assert d.has_class("hazard")
                await pilot.press("enter")
            elif isinstance(d, ChoiceDialog):
                raise AssertionError(f"unexpected choice {d.key}: {d.text}")
            elif isinstance(d, TextDialog):
                assert d.key == "scan/file"
                await type_text(pilot, "scan")
                await pilot.press("enter")
            await pilot.pause()
        await wait_for(pilot, lambda: app.model.status == "completed", "completion")
        assert paused and refused
        assert "exposure/start" in seen and "postcure/place" in seen
        assert hazards[0].startswith("PRINTER UV ON") and hazards[1] == ""
        assert hazards[2].startswith("LAMP UV ON") and hazards[3] == ""
        assert app.uv == ""
        run_id = app.model.run_id

        # A second run, aborted at its first prompt through F8 and a confirmation.
        await pilot.press("n")
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the sample list")
        await pilot.press("enter")
        await accept_parameters(pilot, app)
        await wait_for(pilot, lambda: dialog(app) is not None, "the first prompt")
        assert isinstance(dialog(app), MeasureDialog)
        await pilot.press("f8")
        await wait_for(pilot, lambda: isinstance(app.screen, YesNoDialog), "the abort question")
        await pilot.press("y")
        await wait_for(pilot, lambda: app.model.status == "aborted", "the abort")
        await wait_for(pilot, lambda: dialog(app) is None, "the prompt to close")
        aborted_id = app.model.run_id
        await app.close_station()

    db = bench.context.db
    with db.read() as session:
        done = session.get(Run, run_id)
        aborted = session.get(Run, aborted_id)
        assert done is not None and done.status == "completed"
        assert aborted is not None and aborted.status == "aborted"
        kinds = list(session.scalars(select(Event.kind).where(Event.run_id == run_id)))
        assert "run.paused" in kinds and "run.resumed" in kinds
        assert kinds.count("lamp.on") == 1 and kinds.count("lamp.off") == 1
        typed = session.scalars(
            select(Measurement).where(
                Measurement.run_id == run_id, Measurement.quantity == "length"
            )
        ).all()
        assert len(typed) == 10
        assert {m.value for m in typed if m.step == 1} == {20.0}
        masses = session.scalars(
            select(Measurement).where(Measurement.run_id == run_id, Measurement.quantity == "mass")
        ).all()
        assert masses and all(m.value > 0 for m in masses)


async def test_closing_the_tui_stops_the_run_resumably(app: PmtLabApp, bench: Any) -> None:
    async with app.run_test(size=(100, 32)) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        await pilot.press("n")
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the sample list")
        await pilot.press("enter")
        await accept_parameters(pilot, app)
        await wait_for(pilot, lambda: dialog(app) is not None, "the first prompt")
        run_id = app.model.run_id
        await app.close_station()
    with bench.context.db.read() as session:
        run = session.get(Run, run_id)
        assert run is not None and run.status == "paused"  # offered for resume next time
        kinds = list(session.scalars(select(Event.kind).where(Event.run_id == run_id)))
    assert kinds[-2:] == ["devices.safe", "run.stopped"] and "run.aborted" not in kinds


async def test_an_app_ended_from_outside_stops_the_run_resumably(
    app: PmtLabApp, bench: Any
) -> None:
    """A closed browser tab (pmt-lab serve) or a SIGTERM ends the app without its quit
    dialog: the run is stopped, resumable, never aborted by the cancelled worker."""
    async with app.run_test(size=(100, 32)) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        await pilot.press("n")
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the sample list")
        await pilot.press("enter")
        await accept_parameters(pilot, app)
        await wait_for(pilot, lambda: dialog(app) is not None, "the first prompt")
        run_id = app.model.run_id
        app.exit()
        await pilot.pause()
    with bench.context.db.read() as session:
        run = session.get(Run, run_id)
        assert run is not None and run.status == "paused"
        kinds = list(session.scalars(select(Event.kind).where(Event.run_id == run_id)))
    assert kinds[-2:] == ["devices.safe", "run.stopped"] and "run.aborted" not in kinds
