"""The Designs screen: stored designs, their parameters and bitmap; new designs.

A new design runs the inverse-design pipeline in a thread worker (the event loop stays
responsive) and stores the design with its files; it may be attached to a sample.
"""

from __future__ import annotations

import asyncio
import io
import json
import logging
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select
from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.widgets import DataTable, Static

from pmt_lab import records
from pmt_lab.db import Database
from pmt_lab.db.models import Design
from pmt_lab.db.repository import Actor, find_sample
from pmt_lab.db.store import FileStore
from pmt_lab.errors import BadInputError
from pmt_lab.tui.design_worker import PERIMETERS, TARGETS, compute_design, compute_in_child
from pmt_lab.tui.dialogs import FormDialog
from pmt_lab.tui.messages import DesignDone
from pmt_lab.tui.screens.base import PmtScreen
from pmt_lab.tui.sweeps import SweepInfo, best_lines, best_pixels, list_sweeps
from pmt_lab.tui.widgets import BitmapPreview

logger = logging.getLogger(__name__)


@dataclass
class DesignInfo:
    """A stored design as the screen shows it."""

    id: int
    target: str
    perimeter: str
    printer: str
    pattern_mm: tuple[float, float] | None
    predicted_pct: float | None
    report: dict[str, Any] = field(default_factory=dict)


def residual_bound(residual_rad: float) -> str:
    """A solver residual as the power of ten above it ("< 1e-13 rad").

    The residual's digits at 1e-14 are rounding noise that changes with the BLAS and the
    machine; the decade is what a user reads from it.
    """
    if not np.isfinite(residual_rad) or residual_rad <= 0.0:
        return f"{residual_rad:.1e} rad"
    return f"< 1e{int(np.floor(np.log10(residual_rad))) + 1} rad"


def read_design(db: Database, design: Design) -> DesignInfo:
    """The design's row and report (pattern size in mm, solver figures)."""
    report: dict[str, Any] = {}
    sha = design.files.get("report")
    if sha and sha in db.store:
        report = json.loads(db.store.read_bytes(str(sha)))
    size = report.get("pattern_size_mm")
    return DesignInfo(
        design.id,
        design.target,
        str(design.parameters.get("perimeter", "?")),
        design.printer_profile,
        (float(size[0]), float(size[1])) if size else None,
        design.predicted_deviation_pct,
        report,
    )


def design_pixels(db: Database, design: Design) -> NDArray[np.bool_] | None:
    """The design's bitmap from its PNG in the file store."""
    from PIL import Image

    sha = design.files.get("png")
    if not sha or sha not in db.store:
        return None
    return np.asarray(Image.open(io.BytesIO(db.store.read_bytes(str(sha)))).convert("L")) > 127


def store_design(
    db: Database, actor: Actor, computed: dict[str, Any], printer: str, sample_label: str = ""
) -> dict[str, Any]:
    """Store a design the worker computed; attach it to ``sample_label`` if given."""
    sample_id = None
    if sample_label:
        with db.read() as session:
            sample = find_sample(session, sample_label)
            if sample is None:
                raise BadInputError(f"no sample {sample_label!r}")
            sample_id = sample.id
    files: dict[str, str] = computed["files"]
    mesh = computed.get("target_mesh")
    design_id = records.store_design_files(
        db,
        actor,
        computed["target"],
        Path(mesh).read_bytes() if mesh else None,
        printer,
        files,
        sample_id=sample_id,
        perimeter=None,
    )
    report = json.loads(Path(files["report"]).read_text())
    return {
        "design_id": design_id,
        "pattern_size_mm": report.get("pattern_size_mm"),
        "iterations": computed["iterations"],
    }


def design_and_store(
    db: Database,
    actor: Actor,
    target_name: str,
    perimeter: str,
    printer: str,
    sample_label: str = "",
) -> dict[str, Any]:
    """Design ``target_name`` here (blocking) and store it; for scripts and set-up."""
    with tempfile.TemporaryDirectory() as tmp:
        computed = compute_design(target_name, perimeter, printer, tmp)
        return store_design(db, actor, computed, printer, sample_label)


class DesignsScreen(PmtScreen):
    """Designs and their bitmaps."""

    SCREEN_TITLE = "Designs"
    BINDINGS: ClassVar[list[BindingType]] = [Binding("n", "new_design", "New design")]

    def __init__(self) -> None:
        super().__init__()
        self._designs: dict[int, DesignInfo] = {}
        self._sweeps: dict[str, SweepInfo] = {}

    def compose_body(self) -> ComposeResult:
        with Horizontal(id="designs-layout"):
            with Vertical(id="designs-left"):
                yield DataTable(id="designs", cursor_type="row")
                yield _sweeps_table()
                yield Static("", id="design-detail")
            yield BitmapPreview(id="bitmap")

    def on_mount(self) -> None:
        super().on_mount()
        self.query_one("#designs", DataTable).add_columns(
            "id", "target", "perimeter", "pattern mm", "pred. dev."
        )
        self.query_one("#sweeps", DataTable).add_columns(
            "sweep", "points", "done", "failed", "best"
        )
        self.watch(self.app, "data_revision", self._reload)

    def _reload(self, _: int = 0) -> None:
        self._load()

    def _read_all(self) -> list[DesignInfo]:
        db = self.pmt.context.db
        with db.read() as session:
            return [read_design(db, d) for d in session.scalars(select(Design).order_by(Design.id))]

    @work(group="designs-load", exclusive=True, exit_on_error=False)
    async def _load(self) -> None:
        self._sweeps = {s.name: s for s in await asyncio.to_thread(list_sweeps, self._store())}
        sweeps = self.query_one("#sweeps", DataTable)
        sweeps.clear()
        for sweep in self._sweeps.values():
            best = (sweep.best or {}).get("prediction", {}).get("mean_deviation_pct")
            shown = f"{best:.2f} %" if best is not None else "-"
            sweeps.add_row(
                sweep.name,
                str(sweep.points),
                str(sweep.done),
                str(sweep.failed),
                shown,
                key=sweep.name,
            )
        sweeps.display = bool(self._sweeps)  # no sweeps: the screen as before
        designs = await asyncio.to_thread(self._read_all)
        self._designs = {d.id: d for d in designs}
        table = self.query_one("#designs", DataTable)
        table.clear()
        for d in designs:
            size = f"{d.pattern_mm[0]:.1f} × {d.pattern_mm[1]:.1f}" if d.pattern_mm else "-"
            pred = f"{d.predicted_pct:.2f} %" if d.predicted_pct is not None else "-"
            table.add_row(str(d.id), d.target, d.perimeter, size, pred, key=str(d.id))
        if designs:
            self._show(designs[0].id)
        else:
            self.query_one("#design-detail", Static).update("no designs yet: press n")
            self.query_one(BitmapPreview).show(None)

    @on(DataTable.RowHighlighted, "#designs")
    def _highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.row_key.value is not None:
            self._show(int(event.row_key.value))

    def _store(self) -> FileStore:
        return self.pmt.context.db.store

    @on(DataTable.RowHighlighted, "#sweeps")
    @on(DataTable.RowSelected, "#sweeps")
    def _sweep_highlighted(self, event: DataTable.RowHighlighted | DataTable.RowSelected) -> None:
        if event.row_key.value is not None:
            self._show_sweep(str(event.row_key.value))

    @work(group="designs-show", exclusive=True, exit_on_error=False)
    async def _show_sweep(self, name: str) -> None:
        """The sweep's best point: its parameters, prediction and bitmap."""
        info = self._sweeps.get(name)
        if info is None:
            return
        self.query_one("#design-detail", Static).update("\n".join(best_lines(info)))
        pixels = await asyncio.to_thread(best_pixels, self._store(), info)
        self.query_one(BitmapPreview).show(pixels)

    @work(group="designs-show", exclusive=True, exit_on_error=False)
    async def _show(self, design_id: int) -> None:
        info = self._designs.get(design_id)
        if info is None:
            return
        db = self.pmt.context.db

        def pixels() -> NDArray[np.bool_] | None:
            with db.read() as session:
                row = session.get(Design, design_id)
                return design_pixels(db, row) if row is not None else None

        solver = info.report.get("solver", {})
        lines = [f"[b]design {info.id}[/b]: {info.target}, {info.perimeter} perimeter"]
        lines.append(f"printer {info.printer}")
        if info.pattern_mm:
            lines.append(f"pattern {info.pattern_mm[0]:.1f} × {info.pattern_mm[1]:.1f} mm")
        if solver:
            lines.append(
                f"solver {solver.get('iterations')} iterations, developability "
                + residual_bound(float(solver.get("developability_residual_rad", 0.0)))
            )
        params = info.report.get("parameters", {})
        if params:
            lines.append(
                f"rod width {params.get('rod_width_mm')} mm, shrink {params.get('shrink')}"
            )
        lines.append(
            "predicted deviation "
            + (f"{info.predicted_pct:.2f} %" if info.predicted_pct is not None else "not computed")
        )
        self.query_one("#design-detail", Static).update("\n".join(lines))
        self.query_one(BitmapPreview).show(await asyncio.to_thread(pixels))

    @work(group="designs-dialog", exclusive=True, exit_on_error=False)
    async def action_new_design(self) -> None:
        """Ask for target and perimeter, then design in a thread worker."""
        answers = await self.app.push_screen_wait(
            FormDialog(
                "New design",
                "Design a built-in target for this station's printer; optionally attach it "
                "to a sample (its label).",
                [
                    ("target", "target", "dome", TARGETS),
                    ("perimeter", "perimeter", "none", PERIMETERS),
                    ("sample", "sample", "", None),
                ],
                lambda a: None,
            )
        )
        if answers is None:
            return
        self.notify(f"designing {answers['target']} ({answers['perimeter']} perimeter)…")
        self.run_design(answers["target"], answers["perimeter"], answers["sample"])

    @work(group="design", exclusive=True, exit_on_error=False)
    async def run_design(self, target: str, perimeter: str, sample: str = "") -> None:
        """Design in a child process, store in a thread; the result comes back as a message."""
        ctx = self.pmt.context
        printer = _printer_profile(self.pmt)
        try:
            if sample:
                with ctx.db.read() as session:
                    if find_sample(session, sample) is None:
                        raise BadInputError(f"no sample {sample!r}")
            with tempfile.TemporaryDirectory() as tmp:
                computed = await compute_in_child(target, perimeter, printer, tmp)
                summary = await asyncio.to_thread(
                    store_design, ctx.db, ctx.actor, computed, printer, sample
                )
        except Exception as exc:
            logger.exception("design failed")
            self.post_message(DesignDone(None, {}, f"{type(exc).__name__}: {exc}"))
            return
        self.post_message(DesignDone(int(summary["design_id"]), summary))

    @on(DesignDone)
    def _done(self, message: DesignDone) -> None:
        if message.error:
            self.notify(f"design failed: {message.error}", severity="error")
            return
        size = message.summary.get("pattern_size_mm") or [0.0, 0.0]
        self.notify(f"design {message.design_id} stored: pattern {size[0]:.1f} × {size[1]:.1f} mm")
        self.pmt.data_revision += 1


def _sweeps_table() -> DataTable[str]:
    """The sweeps ``pmt-lab sweep`` ran (hidden until there is one)."""
    table: DataTable[str] = DataTable(id="sweeps", cursor_type="row")
    table.styles.height = "auto"
    table.styles.max_height = 8
    table.display = False
    return table


def _printer_profile(app: Any) -> str:
    station = app.station
    if station is not None:
        return str(station.printer.profile.key)
    from pmt_lab.design.pipeline import DesignParameters

    return str(DesignParameters().printer)
