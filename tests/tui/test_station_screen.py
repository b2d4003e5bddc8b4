"""The Station screen at 80 columns: the highlighted device in full below the table, and a
check keeps the technician's place in the table."""

from __future__ import annotations

from typing import Any

from textual.widgets import DataTable, Static

from pmt_lab.tui.app import PmtLabApp
from tests.tui.test_run import wait_for


async def test_a_check_keeps_the_row_and_shows_it_in_full(app: PmtLabApp) -> None:
    async with app.run_test(size=(80, 24)) as pilot:
        await app.wait_for_station()
        await pilot.press("2")
        table: Any = app.screen.query_one("#devices", DataTable)
        await wait_for(pilot, lambda: table.row_count == 4, "the device rows")
        await pilot.press("down", "down")
        await pilot.press("c")
        panel = app.screen.query_one("#device-detail", Static)
        await wait_for(pilot, lambda: "mW/cm²" in str(panel.render()), "the radiometer reading")
        text = str(panel.render())
        assert text.startswith("radiometer · SIMULATED · connected")
        # the identity the 80-column table cuts off is readable here
        assert "S/N" in text
        assert table.cursor_row == 2
