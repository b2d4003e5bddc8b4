"""The Measurements screen: a sample's readings, entry per step and region, corrections.

A correction never overwrites: it adds a new row that supersedes the old one (the old
row stays, marked), with the reason in its note and a ``measurement.corrected`` event in
the audit log. Reports use only rows that are not superseded.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from typing import ClassVar

from sqlalchemy import select
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.widgets import DataTable, Static

from pmt_lab.db.csv_import import CSV_QUANTITIES, PLAUSIBLE
from pmt_lab.db.models import Measurement, Sample
from pmt_lab.db.repository import Actor, measurements_for_sample, record_event
from pmt_lab.errors import BadInputError
from pmt_lab.steps import DIMENSION_STEPS, parse_step
from pmt_lab.tui.dialogs import FormDialog, PickDialog, parse_number
from pmt_lab.tui.screens.base import PmtScreen
from pmt_lab.units import to_canonical

logger = logging.getLogger(__name__)

STEP_CHOICES = tuple(f"{s.number} {s.name}" for s in DIMENSION_STEPS)
UNITS = {"length": "mm", "thickness": "mm", "mass": "g"}


@dataclass(frozen=True)
class Entry:
    """A checked reading, in its canonical unit."""

    step: int
    quantity: str
    region: str
    value: float
    unit: str


def check_entry(answers: dict[str, str]) -> Entry:
    """Validate a typed reading; raise :class:`BadInputError` naming field, value, range."""
    step = parse_step(answers["step"].split()[0]).number
    quantity = answers["quantity"]
    if quantity not in CSV_QUANTITIES:
        raise BadInputError(f"quantity {quantity!r}: use {', '.join(CSV_QUANTITIES)}")
    region = answers["region"]
    if region not in ("irr", "non"):
        raise BadInputError(f"region {region!r}: use irr or non")
    try:
        raw = parse_number(answers["value"])
    except ValueError:
        raise BadInputError(f"value {answers['value']!r} is not a number") from None
    value, unit = to_canonical(quantity, raw, answers.get("unit") or UNITS[quantity])
    low, high = PLAUSIBLE[quantity]
    if not math.isfinite(value) or not low < value <= high:
        raise BadInputError(
            f"{quantity} {value:g} {unit} is outside the plausible range ({low:g}, {high:g}] {unit}"
        )
    return Entry(step, quantity, region, value, unit)


def add_measurement(
    db: object, actor: Actor, sample_id: int, entry: Entry, instrument: str = "manual"
) -> int:
    """Store a new reading for the sample (with its event); return its id."""
    from pmt_lab.db import Database

    assert isinstance(db, Database)
    with db.write() as session:
        row = Measurement(
            sample_id=sample_id,
            step=entry.step,
            quantity=entry.quantity,
            region=entry.region,
            value=entry.value,
            unit=entry.unit,
            instrument=instrument,
            operator=actor.operator,
            station=actor.station,
            source="manual",
        )
        session.add(row)
        session.flush()
        record_event(
            session,
            actor,
            "measurement.entered",
            {"measurement_id": row.id, "value": entry.value, "unit": entry.unit},
            sample_id=sample_id,
        )
        return row.id


def correct_measurement(
    db: object, actor: Actor, measurement_id: int, value: float, reason: str
) -> int:
    """Supersede a reading by a corrected one (the old row stays); return the new id."""
    from pmt_lab.db import Database

    assert isinstance(db, Database)
    if len(reason.strip()) < 5:
        raise BadInputError("give a reason for the correction (at least 5 characters)")
    with db.write() as session:
        old = session.get(Measurement, measurement_id)
        if old is None:
            raise BadInputError(f"no measurement {measurement_id}")
        newer = session.scalars(
            select(Measurement.id).where(Measurement.supersedes_id == measurement_id)
        ).first()
        if newer is not None:
            raise BadInputError(
                f"measurement {measurement_id} was already corrected by {newer}; correct that one"
            )
        low, high = PLAUSIBLE.get(old.quantity, (0.0, math.inf))
        if not math.isfinite(value) or not low < value <= high:
            raise BadInputError(
                f"{old.quantity} {value:g} {old.unit} is outside the plausible range "
                f"({low:g}, {high:g}] {old.unit}"
            )
        row = Measurement(
            sample_id=old.sample_id,
            batch_id=old.batch_id,
            run_id=old.run_id,
            step=old.step,
            quantity=old.quantity,
            region=old.region,
            value=value,
            unit=old.unit,
            instrument=old.instrument,
            operator=actor.operator,
            station=actor.station,
            time=old.time,
            source="correction",
            supersedes_id=old.id,
            note=reason.strip(),
        )
        session.add(row)
        session.flush()
        record_event(
            session,
            actor,
            "measurement.corrected",
            {
                "measurement_id": row.id,
                "supersedes": old.id,
                "old_value": old.value,
                "new_value": value,
                "unit": old.unit,
                "reason": reason.strip(),
            },
            run_id=old.run_id,
            sample_id=old.sample_id,
        )
        return row.id


class MeasurementsScreen(PmtScreen):
    """Enter and correct a sample's readings."""

    SCREEN_TITLE = "Measure"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s", "pick_sample", "Sample"),
        Binding("a", "add", "Add"),
        Binding("k", "caliper", "Read caliper"),
        Binding("e", "edit", "Correct"),
    ]

    def __init__(self) -> None:
        super().__init__()
        self.sample_id: int | None = None
        self.sample_label = ""

    def compose_body(self) -> ComposeResult:
        yield Static("no sample chosen: press s", id="measure-sample")
        yield DataTable(id="measurements", cursor_type="row")
        yield Static("", id="measure-note")

    def on_mount(self) -> None:
        super().on_mount()
        self.query_one("#measurements", DataTable).add_columns(
            "id", "step", "region", "quantity", "value", "unit", "instrument", "note"
        )
        self.watch(self.app, "data_revision", self._reload)

    def _reload(self, _: int = 0) -> None:
        if self.sample_id is not None:
            self._load()

    def _rows(self) -> list[tuple[str, ...]]:
        assert self.sample_id is not None
        with self.pmt.context.db.read() as session:
            sample = session.get(Sample, self.sample_id)
            if sample is None:
                return []
            rows = measurements_for_sample(session, sample)
            superseded = {m.supersedes_id: m.id for m in rows if m.supersedes_id is not None}
            out: list[tuple[str, ...]] = []
            for m in rows:
                if (
                    m.quantity not in CSV_QUANTITIES
                    or m.run_id is not None
                    and m.quantity == "mass"
                ):
                    continue  # weighings of a run are shown on the Run screen
                note = m.note
                if m.id in superseded:
                    note = f"superseded by {superseded[m.id]}"
                elif m.supersedes_id is not None:
                    note = f"corrects {m.supersedes_id}: {m.note}"
                out.append(
                    (
                        str(m.id),
                        str(m.step),
                        m.region or "-",
                        m.quantity,
                        f"{m.value:.3f}",
                        m.unit,
                        m.instrument,
                        note,
                    )
                )
            return out

    @work(group="measure-load", exclusive=True, exit_on_error=False)
    async def _load(self) -> None:
        rows = await asyncio.to_thread(self._rows)
        table = self.query_one("#measurements", DataTable)
        table.clear()
        for row in rows:
            table.add_row(*row, key=row[0])
        self.query_one("#measure-sample", Static).update(
            f"[b]{self.sample_label}[/b]: {len(rows)} readings (s: other sample, a: add, "
            "k: read caliper, e: correct the selected one)"
        )

    def show_sample(self, sample_id: int, label: str) -> None:
        """Show ``sample_id``'s readings."""
        self.sample_id, self.sample_label = sample_id, label
        self._load()

    def _samples(self) -> list[tuple[int, str]]:
        with self.pmt.context.db.read() as session:
            return [
                (s.id, f"{s.label}  ({s.status})")
                for s in session.scalars(select(Sample).order_by(Sample.id))
            ]

    @work(group="measure-dialog", exclusive=True, exit_on_error=False)
    async def action_pick_sample(self) -> None:
        """Choose the sample."""
        rows = await asyncio.to_thread(self._samples)
        if not rows:
            self.notify("no samples yet (Samples screen, 3)")
            return
        sample_id = await self.app.push_screen_wait(PickDialog("Sample", "Whose readings?", rows))
        if sample_id is not None:
            self.show_sample(sample_id, dict(rows)[sample_id].split()[0])

    async def _entry_form(self, value: str = "", instrument: str = "manual") -> None:
        if self.sample_id is None:
            self.notify("choose a sample first (s)")
            return

        def validate(answers: dict[str, str]) -> str | None:
            try:
                check_entry(answers)
            except BadInputError as exc:
                return str(exc)
            return None

        answers = await self.app.push_screen_wait(
            FormDialog(
                "New reading",
                f"{self.sample_label}: a reading after one of the Table 1 steps.",
                [
                    ("step", "step", STEP_CHOICES[0], STEP_CHOICES),
                    ("quantity", "quantity", "length", CSV_QUANTITIES),
                    ("region", "region", "irr", ("irr", "non")),
                    ("value", "value", value, None),
                    ("unit", "unit (mm, µm, g…)", "", None),
                ],
                validate,
            )
        )
        if answers is None:
            return
        entry = check_entry(answers)
        ctx = self.pmt.context
        sample_id = self.sample_id
        await asyncio.to_thread(add_measurement, ctx.db, ctx.actor, sample_id, entry, instrument)
        self.notify(f"recorded {entry.quantity} {entry.value:g} {entry.unit}")
        self.pmt.data_revision += 1

    @work(group="measure-dialog", exclusive=True, exit_on_error=False)
    async def action_add(self) -> None:
        """Type a reading."""
        await self._entry_form()

    @work(group="measure-dialog", exclusive=True, exit_on_error=False)
    async def action_caliper(self) -> None:
        """Read the caliper and offer the reading for entry."""
        factory = self.pmt.context.caliper
        station = self.pmt.station
        caliper = factory(station) if factory is not None and station is not None else None
        if caliper is None:
            self.notify("no caliper readout on this station: type the reading (a)")
            return
        try:
            value = await caliper.read()
        except Exception as exc:
            self.notify(f"caliper: {exc}", severity="error")
            return
        await self._entry_form(f"{value:.3f}", "caliper")

    @work(group="measure-dialog", exclusive=True, exit_on_error=False)
    async def action_edit(self) -> None:
        """Correct the selected reading (a new row supersedes it; a reason is required)."""
        table = self.query_one("#measurements", DataTable)
        if table.row_count == 0:
            return
        row = table.get_row_at(table.cursor_coordinate.row)
        measurement_id = int(row[0])

        def validate(answers: dict[str, str]) -> str | None:
            try:
                parse_number(answers["value"])
            except ValueError as exc:
                return str(exc)
            if len(answers["reason"]) < 5:
                return "give a reason for the correction (at least 5 characters)"
            return None

        answers = await self.app.push_screen_wait(
            FormDialog(
                f"Correct reading {measurement_id}",
                f"{row[3]} {row[2]} after step {row[1]}: {row[4]} {row[5]}. The old value stays "
                "in the record, marked as superseded.",
                [
                    ("value", f"new value ({row[5]})", str(row[4]), None),
                    ("reason", "reason", "", None),
                ],
                validate,
            )
        )
        if answers is None:
            return
        ctx = self.pmt.context
        try:
            await asyncio.to_thread(
                correct_measurement,
                ctx.db,
                ctx.actor,
                measurement_id,
                parse_number(answers["value"]),
                answers["reason"],
            )
        except BadInputError as exc:
            self.notify(str(exc), severity="error")
            return
        self.notify(f"reading {measurement_id} corrected")
        self.pmt.data_revision += 1
