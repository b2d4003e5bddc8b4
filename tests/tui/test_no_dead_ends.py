"""No dead ends at the bench: a run needs a design (or the calibration pattern, chosen);
every decision dialog can be left with Esc to a safe, stopped run that F5 or r resumes; a
scan path that fails is asked again, kept to correct, with a file picker; a prompt waits
while the technician is in a dialog of their own, then brings the Run screen forward."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import select
from textual.widgets import DirectoryTree, Input

from pmt_lab.db.models import Event, Run
from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.dialogs import ChoiceDialog, FileDialog, FormDialog, PickDialog
from tests.tui.test_run import accept_parameters, dialog, type_text, wait_for
from tests.tui.test_uv_safety import lamp_lit, seed_run, time_held, to_lamp_on


async def test_a_sample_without_a_design_needs_the_calibration_pattern_chosen(
    bench: Any,
) -> None:
    app = PmtLabApp(bench.context, offer_resume=False)
    async with app.run_test(size=(100, 32)) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        for answer in ("escape", "down"):
            await pilot.press("n")
            await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the samples")
            await pilot.press("down", "enter")  # PF-01-02: no design
            await wait_for(
                pilot,
                lambda: (
                    isinstance(app.screen, PickDialog) and app.screen.dialog_title == "No design"
                ),
                "the design question",
            )
            assert isinstance(app.screen, PickDialog) and "no design" in app.screen.text
            if answer == "escape":
                await pilot.press("escape")
                await pilot.pause()
                assert app.active_run is None  # nothing started, nothing swells for 12 h
            else:
                await pilot.press("down", "enter")  # the calibration pattern
                await accept_parameters(pilot, app)
        await wait_for(pilot, lambda: app.active_run is not None, "the run")
        run_id = app.model.run_id
        await wait_for(pilot, lambda: dialog(app) is not None, "the first prompt")
        await app.close_station()
    with bench.context.db.read() as session:
        row = session.get(Run, run_id)
        assert row is not None and row.parameters["exposure_pattern"] == "calibration"


async def test_esc_on_a_fault_leaves_a_safe_stopped_run_that_resumes(
    app: PmtLabApp, bench: Any
) -> None:
    async with app.run_test(size=(100, 32)) as pilot:
        run_id = await to_lamp_on(pilot, app, bench)
        async with time_held(bench.clock):
            await pilot.press("enter")
            await wait_for(pilot, lambda: "LAMP UV ON" in app.uv, "the lamp banner")
            assert app.station is not None
            radiometer = app.station.radiometer
            read = radiometer.irradiance

            async def pulled() -> float:
                radiometer.irradiance = read  # type: ignore[method-assign]
                raise OSError("radiometer cable pulled")

            radiometer.irradiance = pulled  # type: ignore[method-assign]
        await wait_for(pilot, lambda: isinstance(dialog(app), ChoiceDialog), "the fault")
        await pilot.press("escape")  # not now: safe, stopped, resumable
        await wait_for(pilot, lambda: not app.run_active(), "the stop")
        assert app.model.status == "paused" and not lamp_lit(app) and dialog(app) is None
        await pilot.press("f5")  # goes on: the cut-short post-cure asks repeat or scrap
        await wait_for(pilot, lambda: isinstance(dialog(app), ChoiceDialog), "the decision")
        assert dialog(app).key == "interrupted/postcure"
        await pilot.press("escape")  # put off again
        await wait_for(pilot, lambda: not app.run_active(), "the second stop")
        await pilot.press("r")  # the unfinished runs, any time
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the runs")
        await pilot.press("enter")
        await wait_for(pilot, lambda: isinstance(dialog(app), ChoiceDialog), "the decision")
        await pilot.press("2")  # scrap
        await wait_for(pilot, lambda: app.model.status == "scrapped", "the scrap")
        await app.close_station()
    with bench.context.db.read() as session:
        kinds = list(session.scalars(select(Event.kind).where(Event.run_id == run_id)))
    assert kinds.count("run.stopped") == 2 and kinds[-1] == "run.scrapped"


class FakeEvaluator:
    def __init__(self) -> None:
        self.paths: list[str] = []

    async def evaluate_scan(self, path: str) -> dict[str, object]:
        self.paths.append(path)
        return {"mean_deviation_pct": 4.5, "max_deviation_pct": 14.4}


async def test_a_wrong_scan_path_is_asked_again_editable_with_a_picker(
    app: PmtLabApp, bench: Any, tmp_path: Path
) -> None:
    evaluator = FakeEvaluator()
    bench.context.evaluator_for = lambda sample_id, target: evaluator
    scan = tmp_path / "scans" / "film01.stl"
    scan.parent.mkdir()
    scan.write_text("solid film\nendsolid film\n")
    wrong = str(tmp_path / "film01.stl")
    seed_run(bench.context.db, "scan")
    async with app.run_test(size=(100, 32)) as pilot:
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the resume offer")
        await pilot.press("enter")
        await wait_for(pilot, lambda: isinstance(dialog(app), FileDialog), "the scan prompt")
        field = app.screen.query_one("#answer", Input)
        field.value = wrong
        await pilot.press("enter")
        await wait_for(pilot, lambda: isinstance(dialog(app), ChoiceDialog), "the fault")
        assert "does not exist" in dialog(app).text
        await pilot.press("1")  # retry: asked again, the path kept to correct
        await wait_for(pilot, lambda: isinstance(dialog(app), FileDialog), "asked again")
        field = app.screen.query_one("#answer", Input)
        assert field.value == wrong
        assert app.screen.query_one(DirectoryTree).path == tmp_path
        field.value = ""
        await type_text(pilot, str(scan))
        await pilot.press("enter")
        await wait_for(pilot, lambda: app.model.status == "completed", "the end")
        await app.close_station()
    assert evaluator.paths == [str(scan)]


async def test_a_prompt_waits_for_the_technicians_own_dialog(app: PmtLabApp, bench: Any) -> None:
    seed_run(bench.context.db, "wash")
    async with app.run_test(size=(100, 32)) as pilot:
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the resume offer")
        await pilot.press("enter")
        await wait_for(pilot, lambda: getattr(dialog(app), "key", "") == "wash/start", "wash")
        async with time_held(bench.clock):
            await pilot.press("enter")  # the wash runs (600 s): go and register a batch
            await pilot.press("3", "b")
            await wait_for(pilot, lambda: isinstance(app.screen, FormDialog), "the batch form")
            form = app.screen
            await type_text(pilot, "PF-2026-03")
        await pilot.pause(0.3)
        assert app.screen is form and app.current_mode == "samples"  # the prompt waits
        assert form.query_one(Input).value == "PF-2026-03"
        assert "wash/end" not in app.model.prompt
        await pilot.press("escape")
        await wait_for(pilot, lambda: getattr(dialog(app), "key", "") == "wash/end", "wash end")
        assert app.current_mode == "run"  # brought forward
        await app.close_station()
