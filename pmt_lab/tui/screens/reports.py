"""The Reports screen: Table 1 and Table 2 for a batch (or all samples), exportable."""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path
from typing import ClassVar

from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.widgets import Static

from pmt_lab.db.repository import get_batch, list_batches
from pmt_lab.reports import render
from pmt_lab.reports.tables import specimen_values, table1, table2
from pmt_lab.tui.dialogs import InputDialog, PickDialog
from pmt_lab.tui.screens.base import PmtScreen

logger = logging.getLogger(__name__)

ALL = "all samples"


def compute_tables(db: object, batch: str | None) -> tuple[str, str, str, str]:
    """Table 1 and Table 2 as text and as CSV, for ``batch`` (``None``: every sample)."""
    from pmt_lab.db import Database

    assert isinstance(db, Database)
    with db.read() as session:
        batch_id = get_batch(session, batch).id if batch else None
        values = specimen_values(session, "length", batch_id)
    t1, t2 = table1(values, "length"), table2(values)
    return (
        render.table1_text(t1),
        render.table2_text(t2),
        render.table1_csv(t1),
        render.table2_csv(t2),
    )


def export_tables(folder: str, batch: str | None, csv1: str, csv2: str) -> list[Path]:
    """Write ``table1[-BATCH].csv`` and ``table2[-BATCH].csv`` into ``folder``; an earlier
    export is never overwritten: the new pair takes the next free ``-2``, ``-3``… name."""
    out = Path(folder).expanduser()
    out.mkdir(parents=True, exist_ok=True)
    suffix = f"-{batch}" if batch else ""
    for n in range(1, 10_000):
        tail = suffix if n == 1 else f"{suffix}-{n}"
        paths = [out / f"table1{tail}.csv", out / f"table2{tail}.csv"]
        try:
            with paths[0].open("x", encoding="utf-8") as first:
                first.write(csv1)
        except FileExistsError:
            continue
        if paths[1].exists():
            paths[0].unlink()
            continue
        paths[1].write_text(csv2, encoding="utf-8")
        return paths
    raise OSError(f"no free export name in {out}")


class ReportsScreen(PmtScreen):
    """Table 1 and Table 2."""

    SCREEN_TITLE = "Reports"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("b", "pick_batch", "Batch"),
        Binding("x", "export", "Export CSV"),
    ]

    def __init__(self) -> None:
        super().__init__()
        self.batch_label: str | None = None
        self._csv = ("", "")

    def compose_body(self) -> ComposeResult:
        with VerticalScroll(id="reports-body"):
            yield Static("", id="report-head")
            yield Static("", id="table1")
            yield Static("", id="table2")

    def on_mount(self) -> None:
        super().on_mount()
        self.watch(self.app, "data_revision", self._reload)

    def _reload(self, _: int = 0) -> None:
        self._load()

    @work(group="reports-load", exclusive=True, exit_on_error=False)
    async def _load(self) -> None:
        try:
            text1, text2, csv1, csv2 = await asyncio.to_thread(
                compute_tables, self.pmt.context.db, self.batch_label
            )
        except Exception as exc:
            self.query_one("#report-head", Static).update(f"cannot compute: {exc}")
            return
        self._csv = (csv1, csv2)
        self.query_one("#report-head", Static).update(
            f"[b]{self.batch_label or ALL}[/b] (b: other batch, x: export CSV) — lengths in mm, "
            "mean ± SD (n)"
        )
        self.query_one("#table1", Static).update(f"[b]Table 1[/b]\n{text1}")
        self.query_one("#table2", Static).update(f"[b]Table 2[/b]\n{text2}")

    def _batches(self) -> list[str]:
        with self.pmt.context.db.read() as session:
            return [b.label for b, _ in list_batches(session)]

    @work(group="reports-dialog", exclusive=True, exit_on_error=False)
    async def action_pick_batch(self) -> None:
        """Choose the batch (or all samples)."""
        labels = [ALL, *await asyncio.to_thread(self._batches)]
        index = await self.app.push_screen_wait(
            PickDialog("Batch", "Tables for which batch?", list(enumerate(labels)))
        )
        if index is not None:
            self.batch_label = None if index == 0 else labels[index]
            self._load()

    @work(group="reports-dialog", exclusive=True, exit_on_error=False)
    async def action_export(self) -> None:
        """Write both tables as CSV into a folder."""
        folder = await self.app.push_screen_wait(
            InputDialog(
                "Export",
                "Folder for table1.csv and table2.csv:",
                value=str(Path.cwd() / "reports"),
                validate=lambda t: None if t.strip() else "give a folder",
            )
        )
        if folder is None:
            return
        try:
            paths = await asyncio.to_thread(export_tables, folder, self.batch_label, *self._csv)
        except OSError as exc:
            self.notify(f"export failed: {exc}", severity="error")
            return
        self.notify(f"wrote {paths[0]} and {paths[1].name}")
