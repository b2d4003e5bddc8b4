"""The Designs screen lists the sweeps `pmt-lab sweep` ran and shows the best point."""

from __future__ import annotations

import json
from typing import Any

from textual.widgets import DataTable, Static

from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.sweeps import list_sweeps, sweeps_dir
from pmt_lab.tui.widgets import BitmapPreview
from tests.tui.test_run import wait_for


def _summary(png_path: str) -> dict[str, Any]:
    """What `pmt-lab sweep --json` writes (the keys the screen reads)."""
    return {
        "name": "dome-rods",
        "points": 6,
        "done": 4,
        "failed": 2,
        "results": "/somewhere/results.parquet",
        "best": {
            "key": "ab" * 32,
            "parameters": {"design.shrink": 0.45, "design.rod_width": 0.3},
            "prediction": {"mean_deviation_pct": 3.29, "max_deviation_pct": 9.99},
            "files": {"design.png": png_path},
        },
    }


async def test_designs_screen_lists_sweeps_and_shows_the_best_design(
    app: PmtLabApp, bench: Any, dome_files: dict[str, tuple[str, bytes]]
) -> None:
    store = bench.context.db.store
    digest = store.put_bytes(dome_files["png"][1])
    folder = sweeps_dir(store)
    folder.mkdir(parents=True)
    (folder / "dome-rods.json").write_text(json.dumps(_summary(str(store.path(digest)))))
    (folder / "broken.json").write_text("{not json")
    assert [s.name for s in list_sweeps(store)] == ["dome-rods"]
    async with app.run_test(size=(120, 40)) as pilot:
        await pilot.press("5")
        table: DataTable[str] = app.screen.query_one("#sweeps", DataTable)
        await wait_for(pilot, lambda: table.row_count == 1, "the sweeps table")
        assert table.display
        assert [str(c) for c in table.get_row("dome-rods")] == [
            "dome-rods",
            "6",
            "4",
            "2",
            "3.29 %",
        ]
        table.focus()
        await pilot.press("enter")
        detail = app.screen.query_one("#design-detail", Static)
        await wait_for(pilot, lambda: "sweep dome-rods" in str(detail.content), "the best point")
        text = str(detail.content)
        assert "shrink 0.45, rod_width 0.3" in text
        assert "mean 3.29 %, max 9.99 %" in text
        preview = app.screen.query_one(BitmapPreview)
        await wait_for(pilot, lambda: preview._pixels is not None, "the bitmap")


async def test_no_sweeps_no_table(app: PmtLabApp) -> None:
    async with app.run_test(size=(120, 40)) as pilot:
        await pilot.press("5")
        designs: DataTable[str] = app.screen.query_one("#designs", DataTable)
        await wait_for(pilot, lambda: designs.row_count >= 1, "the designs")
        assert not app.screen.query_one("#sweeps", DataTable).display
