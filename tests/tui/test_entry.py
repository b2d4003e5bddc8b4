"""Reading and entry: F1 lists every key, the command palette has the app's actions, the top
bar keeps every screen in view at 80 columns, and an export never overwrites an earlier one."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from textual.widgets import Input, Static

from pmt_lab.db.models import Run
from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.dialogs import FormDialog, PickDialog
from pmt_lab.tui.help import HelpScreen, app_commands
from pmt_lab.tui.screens.reports import export_tables
from pmt_lab.tui.widgets import StationBar
from tests.tui.test_run import wait_for


async def test_f1_lists_every_key(bench: Any) -> None:
    app = PmtLabApp(bench.context, offer_resume=False)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        await pilot.press("f1")
        await wait_for(pilot, lambda: isinstance(app.screen, HelpScreen), "the help")
        text = str(app.screen.query_one("#help-keys", Static).render())
        for key, what in (
            ("F5", "Pause/Resume"),
            ("F8", "Abort run"),
            ("f", "Speed"),
            ("Ctrl+Q", "Quit"),
            ("r", "Resume run"),
            ("n", "New run"),
            ("x", "Export CSV"),
            ("6", "Reports screen"),
            ("Esc", "not now"),
        ):
            assert any(line.split()[:1] == [key] and what in line for line in text.splitlines()), (
                key,
                what,
                text,
            )
        await pilot.press("escape")
        await wait_for(pilot, lambda: not isinstance(app.screen, HelpScreen), "closed")
        await app.close_station()


async def test_the_palette_has_the_apps_actions(bench: Any) -> None:
    app = PmtLabApp(bench.context, offer_resume=False)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        titles = [c.title for c in app.get_system_commands(app.screen)]
        for title in (
            "Run: new run",
            "Run: pause or resume",
            "Run: resume an unfinished run",
            "Run: abort",
            "Screen: Reports",
            "Help: keys",
            "Quit",
        ):
            assert title in titles
        (reports,) = [c for c in app_commands(app) if c.title == "Screen: Reports"]
        reports.callback()
        await wait_for(pilot, lambda: app.current_mode == "reports", "the Reports screen")
        await app.close_station()


async def test_the_top_bar_keeps_every_screen_at_80_columns(bench: Any) -> None:
    app = PmtLabApp(bench.context, offer_resume=False)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        await pilot.pause()
        bar = app.screen.query_one(StationBar)
        tabs = bar.query_one("#bar-tabs", Static)
        text = str(tabs.render())
        assert "6 Rept" in text and "5 Dsgn" in text and "1 Run" in text
        assert tabs.size.width >= len(text.rstrip())  # nothing cut off
        await app.close_station()


def test_an_export_never_overwrites_an_earlier_one(tmp_path: Path) -> None:
    first = export_tables(str(tmp_path), "PF-01", "a,b\n", "c,d\n")
    second = export_tables(str(tmp_path), "PF-01", "e,f\n", "g,h\n")
    assert [p.name for p in first] == ["table1-PF-01.csv", "table2-PF-01.csv"]
    assert [p.name for p in second] == ["table1-PF-01-2.csv", "table2-PF-01-2.csv"]
    assert first[0].read_text() == "a,b\n" and second[1].read_text() == "g,h\n"


async def test_new_run_sets_the_parameters_validated_and_kept_on_error(bench: Any) -> None:
    app = PmtLabApp(bench.context, offer_resume=False)
    async with app.run_test(size=(100, 32)) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        await pilot.press("n")
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the samples")
        await pilot.press("enter")
        await wait_for(pilot, lambda: isinstance(app.screen, FormDialog), "the parameters")
        form = app.screen
        assert form.query_one("#f-weigh_interval", Input).value == "240"  # min
        form.query_one("#f-exposure", Input).value = "120"
        await pilot.press("enter")
        await pilot.pause()
        error = str(form.query_one("#dialog-error", Static).render())
        assert "outside the paper's 80–90 s" in error and app.screen is form
        form.query_one("#f-exposure_override_reason", Input).value = "thick batch, 2 mm film"
        form.query_one("#f-weigh_interval", Input).value = "0.5"
        await pilot.press("enter")
        await pilot.pause()
        error = str(form.query_one("#dialog-error", Static).render())
        assert "weigh every (min)" in error and "greater than or equal to 1" in error
        assert form.query_one("#f-exposure", Input).value == "120"  # what was typed stays
        form.query_one("#f-weigh_interval", Input).value = "90"
        await pilot.press("enter")
        await wait_for(pilot, lambda: app.active_run is not None, "the run")
        run_id = app.model.run_id
        await app.close_station()
    with bench.context.db.read() as session:
        row = session.get(Run, run_id)
        assert row is not None
        assert row.parameters["exposure"] == 120.0
        assert row.parameters["weigh_interval"] == 5400.0
        assert row.parameters["exposure_override_reason"] == "thick batch, 2 mm film"
