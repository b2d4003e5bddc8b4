"""Import of hand-taken measurements from a CSV file: all rows or none.

Columns: ``sample,step,region,quantity,value,unit`` and optionally
``operator,time,instrument``, in any order. ``step`` is 1–6 or a step name
(:mod:`pmt_lab.steps`), ``region`` is ``irr`` or ``non``, ``quantity`` is ``length``,
``mass`` or ``thickness``; units are converted to mm and g (:mod:`pmt_lab.units`).
``time`` is ISO 8601; a time without a zone is taken as the station's local time.

Every row is checked before anything is written. Any bad row makes the whole import
fail with a list of row numbers (the header is row 1) and reasons; the file is then
stored and its rows written in one transaction.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select

from pmt_lab.db.database import Database
from pmt_lab.db.models import Measurement, Sample
from pmt_lab.db.repository import Actor, get_batch, record_event, store_file
from pmt_lab.db.store import sha256_bytes
from pmt_lab.errors import BadInputError
from pmt_lab.steps import parse_step
from pmt_lab.units import to_canonical

REQUIRED_COLUMNS = ("sample", "step", "region", "quantity", "value", "unit")
OPTIONAL_COLUMNS = ("operator", "time", "instrument")
CSV_QUANTITIES = ("length", "mass", "thickness")

#: Plausible range of each quantity in its canonical unit (exclusive low, inclusive high).
PLAUSIBLE = {"length": (0.0, 500.0), "thickness": (0.0, 20.0), "mass": (0.0, 1000.0)}

#: Most errors listed in one message; the rest are counted.
MAX_LISTED_ERRORS = 50


@dataclass(frozen=True)
class MeasurementRow:
    """One validated CSV row, value in the canonical unit."""

    row: int
    sample: str
    step: int
    region: str
    quantity: str
    value: float
    unit: str
    operator: str | None
    time: dt.datetime | None
    instrument: str

    def key(self) -> tuple[str, int, str, str, dt.datetime | None]:
        """What makes two rows the same reading."""
        return (self.sample, self.step, self.region, self.quantity, self.time)


@dataclass(frozen=True)
class ImportResult:
    """What an import wrote."""

    rows: int
    samples: int
    created_samples: int
    file_sha256: str


def _raise(errors: Sequence[tuple[int, str]], path: Path | str) -> None:
    listed = [f"  row {row}: {reason}" for row, reason in errors[:MAX_LISTED_ERRORS]]
    more = len(errors) - MAX_LISTED_ERRORS
    if more > 0:
        listed.append(f"  … and {more} more")
    raise BadInputError(
        f"{path}: {len(errors)} bad row(s), nothing imported:\n" + "\n".join(listed)
    )


def _parse_time(text: str) -> dt.datetime:
    value = dt.datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    if value.tzinfo is None:
        value = value.astimezone()  # station-local wall time
    return value.astimezone(dt.UTC)


def _parse_row(number: int, record: dict[str, str]) -> tuple[MeasurementRow | None, list[str]]:
    reasons: list[str] = []
    sample = record["sample"].strip()
    if not sample:
        reasons.append("sample is empty")
    step = 0
    try:
        step = parse_step(record["step"]).number
    except BadInputError as exc:
        reasons.append(str(exc))
    region = record["region"].strip().lower()
    if region not in ("irr", "non"):
        reasons.append(f"region {record['region']!r} must be 'irr' or 'non'")
    quantity = record["quantity"].strip().lower()
    value = math.nan
    unit = ""
    if quantity not in CSV_QUANTITIES:
        reasons.append(
            f"quantity {record['quantity']!r} must be one of {', '.join(CSV_QUANTITIES)}"
        )
    else:
        try:
            raw_value = float(record["value"])
        except ValueError:
            reasons.append(f"value {record['value']!r} is not a number")
        else:
            try:
                value, unit = to_canonical(quantity, raw_value, record["unit"])
            except BadInputError as exc:
                reasons.append(str(exc))
            else:
                low, high = PLAUSIBLE[quantity]
                if not math.isfinite(value) or not low < value <= high:
                    reasons.append(
                        f"value {record['value']} {record['unit'].strip()} is outside the "
                        f"plausible {quantity} range ({low:g}, {high:g}] {unit}"
                    )
    time = None
    if record.get("time", "").strip():
        try:
            time = _parse_time(record["time"])
        except ValueError:
            reasons.append(f"time {record['time']!r} is not ISO 8601 (e.g. 2026-03-01T14:05:00Z)")
    if reasons:
        return None, reasons
    operator = record.get("operator", "").strip() or None
    instrument = record.get("instrument", "").strip() or "manual"
    return (
        MeasurementRow(
            number, sample, step, region, quantity, value, unit, operator, time, instrument
        ),
        [],
    )


def parse_measurements_csv(data: bytes, path: Path | str = "<csv>") -> list[MeasurementRow]:
    """Validate a measurements CSV and return its rows.

    Parameters
    ----------
    data
        The file's bytes (UTF-8, optionally with a byte-order mark).
    path
        Shown in messages.

    Raises
    ------
    BadInputError
        The file is empty, not UTF-8, has wrong columns, or any row is bad; the message
        lists every bad row with its number and reason.
    """
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BadInputError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    if not text.strip():
        raise BadInputError(
            f"{path}: the file is empty; expected a header {','.join(REQUIRED_COLUMNS)}"
        )
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [name.strip().lower() for name in next(reader)]
        body = list(reader)
    except csv.Error as exc:
        raise BadInputError(f"{path}: not a readable CSV file ({exc})") from None
    unknown = [name for name in header if name not in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)]
    missing = [name for name in REQUIRED_COLUMNS if name not in header]
    repeated = sorted({name for name in header if header.count(name) > 1})
    problems = []
    if unknown:
        problems.append(f"unknown column(s) {', '.join(map(repr, unknown))}")
    if missing:
        problems.append(f"missing column(s) {', '.join(missing)}")
    if repeated:
        problems.append(f"column(s) given twice: {', '.join(repeated)}")
    if problems:
        allowed = ",".join(REQUIRED_COLUMNS) + " [," + ",".join(OPTIONAL_COLUMNS) + "]"
        raise BadInputError(f"{path}: row 1 (header): {'; '.join(problems)}; columns are {allowed}")

    rows: list[MeasurementRow] = []
    errors: list[tuple[int, str]] = []
    seen: dict[tuple[str, int, str, str, dt.datetime | None], int] = {}
    for number, fields in enumerate(body, start=2):
        if not any(field.strip() for field in fields):
            continue  # blank line
        if len(fields) != len(header):
            errors.append((number, f"has {len(fields)} fields, the header has {len(header)}"))
            continue
        parsed, reasons = _parse_row(number, dict(zip(header, fields, strict=True)))
        errors.extend((number, reason) for reason in reasons)
        if parsed is None:
            continue
        first = seen.setdefault(parsed.key(), number)
        if first != number:
            errors.append((number, f"duplicate of row {first}"))
            continue
        rows.append(parsed)
    if errors:
        _raise(errors, path)
    if not rows:
        raise BadInputError(f"{path}: no measurement rows after the header")
    return rows


def import_measurements(
    db: Database, path: Path, actor: Actor, create_in_batch: str | None = None
) -> ImportResult:
    """Validate and import a measurements CSV in one transaction.

    Parameters
    ----------
    db
        The open sample database.
    path
        The CSV file.
    actor
        Operator and station recorded for rows without an ``operator`` column value.
    create_in_batch
        Label of a batch in which samples the database does not know yet are created;
        ``None`` makes unknown samples an error.

    Raises
    ------
    BadInputError
        Any bad row, an unknown sample, or a reading already in the database.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise BadInputError(f"cannot read {path}: {exc.strerror}") from None
    rows = parse_measurements_csv(data, path)
    digest = sha256_bytes(data)
    labels = sorted({row.sample for row in rows})
    with db.write() as session:
        known = {
            s.label: s for s in session.scalars(select(Sample).where(Sample.label.in_(labels)))
        }
        errors: list[tuple[int, str]] = []
        batch = get_batch(session, create_in_batch) if create_in_batch is not None else None
        if batch is None:
            errors.extend(
                (row.row, f"unknown sample {row.sample!r} (register it, or pass --create-in BATCH)")
                for row in rows
                if row.sample not in known
            )
        existing: dict[tuple[str, int, str, str], list[Measurement]] = {}
        for label, m in session.execute(
            select(Sample.label, Measurement)
            .join(Sample, Measurement.sample_id == Sample.id)
            .where(Sample.label.in_(labels))
        ).all():
            existing.setdefault((label, m.step, m.region or "", m.quantity), []).append(m)
        for row in rows:
            for m in existing.get(row.key()[:4], []):
                if row.time is None or m.time == row.time:
                    errors.append(
                        (
                            row.row,
                            f"already in the database (measurement {m.id}); "
                            "give a time for a repeat reading, or correct the stored "
                            "one instead of re-importing",
                        )
                    )
                    break
        if errors:
            _raise(sorted(errors), path)
        created = 0
        for label in labels:
            if label not in known:
                assert batch is not None
                sample = Sample(
                    label=label, batch=batch, operator=actor.operator, station=actor.station
                )
                session.add(sample)
                known[label] = sample
                created += 1
        session.flush()
        store_file(session, db.store, data, "measurements-csv", Path(path).name)
        now = dt.datetime.now(dt.UTC)
        session.add_all(
            Measurement(
                sample_id=known[row.sample].id,
                step=row.step,
                quantity=row.quantity,
                region=row.region,
                value=row.value,
                unit=row.unit,
                instrument=row.instrument,
                operator=row.operator or actor.operator,
                station=actor.station,
                time=row.time or now,
                recorded_at=now,
                source=f"csv:{digest}",
            )
            for row in rows
        )
        record_event(
            session,
            actor,
            "measurements.imported",
            {
                "file": Path(path).name,
                "sha256": digest,
                "rows": len(rows),
                "created_samples": created,
            },
        )
    return ImportResult(len(rows), len(labels), created, digest)
