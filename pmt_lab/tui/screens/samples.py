"""The Samples screen: batches and samples, search, create, and a sample's history.

Database reads and writes run on a worker thread; the screen redraws from their results.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass
from typing import ClassVar

from sqlalchemy import select
from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.widgets import DataTable, Input, Static

from pmt_lab.db.models import Design, Evaluation, Run, Sample, Scan
from pmt_lab.db.repository import (
    create_batch,
    create_samples,
    get_batch,
    list_batches,
    measurements_for_sample,
)
from pmt_lab.errors import BadInputError
from pmt_lab.tui.dialogs import FormDialog
from pmt_lab.tui.screens.base import PmtScreen

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SampleRow:
    """One line of the samples table."""

    id: int
    label: str
    batch: str
    status: str
    design: str


def sample_history(session: object, sample_id: int) -> str:
    """A sample's runs, measurements, design and scans as text (mm, g, s)."""
    from sqlalchemy.orm import Session

    assert isinstance(session, Session)
    sample = session.get(Sample, sample_id)
    if sample is None:
        return "no such sample"
    lines = [f"[b]{sample.label}[/b]  batch {sample.batch.label} · {sample.status}"]
    if sample.notes:
        lines.append(sample.notes)
    if sample.design_id is not None:
        design = session.get(Design, sample.design_id)
        if design is not None:
            perimeter = design.parameters.get("perimeter", "?")
            lines.append(
                f"design {design.id}: {design.target}, {perimeter} perimeter, "
                f"{design.printer_profile}"
            )
    runs = session.scalars(select(Run).where(Run.sample_id == sample_id).order_by(Run.id)).all()
    lines.append(f"[b]runs ({len(runs)})[/b]")
    for run in runs:
        lines.append(
            f"  run {run.id} {run.protocol} {run.protocol_version}: {run.status}"
            f" at {run.current_step or '-'}"
        )
    measurements = measurements_for_sample(session, sample)
    superseded = {m.supersedes_id for m in measurements if m.supersedes_id is not None}
    lines.append(f"[b]measurements ({len(measurements)})[/b]")
    for m in measurements:
        if (
            m.quantity not in ("length", "thickness", "mass")
            or m.run_id is not None
            and (m.quantity == "mass")
        ):
            continue
        mark = " (superseded)" if m.id in superseded else ""
        region = m.region or "-"
        lines.append(f"  step {m.step} {region:<3} {m.quantity:<9} {m.value:9.3f} {m.unit}{mark}")
    masses = [m for m in measurements if m.quantity == "mass" and m.run_id is not None]
    if masses:
        lines.append(f"  {len(masses)} weighings, last {masses[-1].value:.4f} g")
    scans = session.scalars(select(Scan).where(Scan.sample_id == sample_id)).all()
    lines.append(f"[b]scans ({len(scans)})[/b]")
    for scan in scans:
        evaluation = session.scalars(
            select(Evaluation).where(Evaluation.scan_id == scan.id)
        ).first()
        score = (
            f": mean {evaluation.mean_deviation_mm:.2f} mm ({evaluation.mean_deviation_pct:.2f} %)"
            if evaluation is not None
            else ""
        )
        if evaluation is not None and (evaluation.chirality or {}).get("mirrored"):
            mirror = evaluation.chirality["mirror_mean_deviation_mm"]  # type: ignore[index]
            score += f" [b red]MIRRORED?[/] (mirror image fits with {mirror:.2f} mm)"
        lines.append(f"  scan {scan.id}, {scan.vertex_count} vertices{score}")
    return "\n".join(lines)


class SamplesScreen(PmtScreen):
    """Batches and samples."""

    SCREEN_TITLE = "Samples"
    AUTO_FOCUS = "#samples"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("slash", "search", "Search"),
        Binding("b", "new_batch", "New batch"),
        Binding("c", "new_samples", "New samples"),
        Binding("r", "run_sample", "Run it"),
    ]

    def compose_body(self) -> ComposeResult:
        with Horizontal(id="samples-layout"):
            with Vertical(id="samples-left"):
                yield Input(placeholder="search label, batch or status  (/)", id="search")
                yield DataTable(id="samples", cursor_type="row")
                yield Static("", id="batches")
            with VerticalScroll(id="samples-right"):
                yield Static("select a sample", id="history")

    def on_mount(self) -> None:
        super().on_mount()
        self.query_one("#samples", DataTable).add_columns("sample", "batch", "status", "design")
        self.watch(self.app, "data_revision", self._reload)

    def _reload(self, _: int = 0) -> None:
        self._load(self.query_one("#search", Input).value)

    def _query(self, text: str) -> tuple[list[SampleRow], str]:
        db = self.pmt.context.db
        needle = text.strip().lower()
        with db.read() as session:
            rows = [
                SampleRow(
                    s.id,
                    s.label,
                    s.batch.label,
                    s.status,
                    str(s.design_id) if s.design_id is not None else "-",
                )
                for s in session.scalars(select(Sample).order_by(Sample.id))
            ]
            batches = "  ".join(f"{b.label} ({n})" for b, n in list_batches(session))
        if needle:
            rows = [r for r in rows if needle in f"{r.label} {r.batch} {r.status}".lower()]
        return rows, batches

    @work(group="samples-load", exclusive=True, exit_on_error=False)
    async def _load(self, text: str) -> None:
        rows, batches = await asyncio.to_thread(self._query, text)
        table = self.query_one("#samples", DataTable)
        table.clear()
        for r in rows:
            table.add_row(r.label, r.batch, r.status, r.design, key=str(r.id))
        self.query_one("#batches", Static).update(f"batches: {batches or 'none yet (b)'}")
        if rows:
            self._show(rows[0].id)
        else:
            self.query_one("#history", Static).update("no samples")

    @on(Input.Changed, "#search")
    def _search(self, event: Input.Changed) -> None:
        self._load(event.value)

    @on(DataTable.RowHighlighted, "#samples")
    def _highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.row_key.value is not None:
            self._show(int(event.row_key.value))

    @work(group="samples-history", exclusive=True, exit_on_error=False)
    async def _show(self, sample_id: int) -> None:
        def read() -> str:
            with self.pmt.context.db.read() as session:
                return sample_history(session, sample_id)

        self.query_one("#history", Static).update(await asyncio.to_thread(read))

    def selected_sample(self) -> int | None:
        """The highlighted sample's id."""
        table = self.query_one("#samples", DataTable)
        if table.row_count == 0:
            return None
        key = table.coordinate_to_cell_key(table.cursor_coordinate).row_key.value
        return int(key) if key is not None else None

    def action_search(self) -> None:
        """Focus the search field."""
        self.query_one("#search", Input).focus()

    @work(group="samples-dialog", exclusive=True, exit_on_error=False)
    async def action_new_batch(self) -> None:
        """Register a batch of parent film."""
        answers = await self.app.push_screen_wait(
            FormDialog(
                "New batch",
                "A batch of parent film.",
                [
                    ("label", "label", "", None),
                    ("formulation", "formulation", "", None),
                    ("notes", "notes", "", None),
                ],
                lambda a: None if a["label"] else "give the batch a label",
            )
        )
        if answers is None:
            return
        ctx = self.pmt.context

        def write() -> None:
            with ctx.db.write() as session:
                create_batch(
                    session, ctx.actor, answers["label"], answers["formulation"], answers["notes"]
                )

        await self._write(write, f"batch {answers['label']} registered")

    @work(group="samples-dialog", exclusive=True, exit_on_error=False)
    async def action_new_samples(self) -> None:
        """Register samples cut from a batch (labels BATCH-01 … or given)."""

        def check(a: dict[str, str]) -> str | None:
            if not a["batch"]:
                return "which batch?"
            if a["labels"]:
                return None
            try:
                n = int(a["count"])
            except ValueError:
                return f"count {a['count']!r} is not a whole number"
            return None if 1 <= n <= 500 else f"count {n} must be within 1–500"

        answers = await self.app.push_screen_wait(
            FormDialog(
                "New samples",
                "Labels separated by spaces, or a count (labels BATCH-01, BATCH-02, …).",
                [
                    ("batch", "batch", "", None),
                    ("count", "count", "1", None),
                    ("labels", "labels", "", None),
                ],
                check,
            )
        )
        if answers is None:
            return
        ctx = self.pmt.context
        labels = answers["labels"].split()
        if not labels:
            n = int(answers["count"])
            width = max(2, len(str(n)))
            labels = [f"{answers['batch']}-{i:0{width}d}" for i in range(1, n + 1)]

        def write() -> None:
            with ctx.db.write() as session:
                batch = get_batch(session, answers["batch"])
                create_samples(session, ctx.actor, batch, labels)

        await self._write(write, f"{len(labels)} sample(s) registered")

    async def _write(self, fn: object, done: str) -> None:
        assert callable(fn)
        try:
            await asyncio.to_thread(fn)
        except BadInputError as exc:
            self.notify(str(exc), severity="error")
            return
        self.notify(done)
        self.pmt.data_revision += 1

    @work(group="samples-dialog", exclusive=True, exit_on_error=False)
    async def action_run_sample(self) -> None:
        """Start the PMT protocol on the highlighted sample (Run screen)."""
        sample_id = self.selected_sample()
        if sample_id is None:
            return
        if await self.pmt.wait_for_station() is None:
            self.notify("the station is not open", severity="error")
            return
        run = await self.pmt.start_run(sample_id)
        if run is not None:
            await self.app.switch_mode("run")
