"""Import of hand-taken measurements from a CSV file: all rows or none.

Columns: ``sample,step,region,quantity,value,unit`` and optionally
``operator,time,instrument``, in any order. ``step`` is 1–6 or a step name
(:mod:`pmt_lab.steps`), ``region`` is ``irr`` or ``non``, ``quantity`` is ``length``,
``mass`` or ``thickness``; units are converted to mm and g (:mod:`pmt_lab.units`).
``time`` is ISO 8601; a time without a zone is taken as the station's local time.

Any bad row makes the whole import fail with a list of row numbers (the header is row 1)
and reasons, and nothing is imported.

Large files (10⁵–10⁶ rows) are streamed: the file is read row by row and its validated
rows are written in chunks of :data:`CHUNK_ROWS`, each in its own short transaction, into
a **staging table** (``import_row``, migration 0004) under a key of this import. Then
one transaction checks the whole file in SQL (duplicates within the file, unknown
samples, readings already stored), creates missing samples, moves every row into
``measurement`` with one ``INSERT … SELECT`` and deletes the staged rows — all or
nothing for the file, and other writers wait for a chunk or for that move (seconds), not
for the whole parse. Memory is bounded by the chunk, not by the file.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import logging
import math
import uuid
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import ColumnElement, and_, delete, func, insert, literal, or_, select
from sqlalchemy import true as sa_true
from sqlalchemy.orm import Session

from pmt_lab.db.database import Database
from pmt_lab.db.models import ImportRow, Measurement, Sample, StoredFile, UTCDateTime
from pmt_lab.db.repository import Actor, check_label, get_batch, record_event
from pmt_lab.db.store import sha256_file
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
#: Rows per staging transaction.
CHUNK_ROWS = 5000
#: Longest operator name in a row (the column's length).
MAX_OPERATOR = 64
#: Staged rows of an import killed part-way are removed by an import this much later.
STALE_STAGING = dt.timedelta(days=1)

logger = logging.getLogger(__name__)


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


def _raise(errors: Sequence[tuple[int, str]], path: Path | str, total: int | None = None) -> None:
    total = len(errors) if total is None else total
    listed = [f"  row {row}: {reason}" for row, reason in errors[:MAX_LISTED_ERRORS]]
    more = total - min(len(errors), MAX_LISTED_ERRORS)
    if more > 0:
        listed.append(f"  … and {more} more")
    raise BadInputError(f"{path}: {total} bad row(s), nothing imported:\n" + "\n".join(listed))


@dataclass
class _Errors:
    """The first :data:`MAX_LISTED_ERRORS` errors of a file and how many there were."""

    listed: list[tuple[int, str]] = field(default_factory=list)
    total: int = 0

    def add(self, row: int, reason: str) -> None:
        self.total += 1
        if len(self.listed) < MAX_LISTED_ERRORS:
            self.listed.append((row, reason))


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
    else:
        try:
            check_label("sample", sample)
        except BadInputError as exc:
            reasons.append(str(exc))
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
        except (ValueError, OverflowError):
            # OverflowError: a valid date whose shift to UTC leaves years 1–9999
            reasons.append(
                f"time {record['time']!r} is not ISO 8601 (e.g. 2026-03-01T14:05:00Z) "
                "within the years 1–9999"
            )
    operator = record.get("operator", "").strip() or None
    if operator is not None and (
        len(operator) > MAX_OPERATOR or any(c in operator for c in "\n\r\t")
    ):
        reasons.append(f"operator must be 1–{MAX_OPERATOR} characters on one line")
    instrument = record.get("instrument", "").strip() or "manual"
    if any(c in instrument for c in "\n\r\t"):
        reasons.append("instrument must be on one line")
    if reasons:
        return None, reasons
    return (
        MeasurementRow(
            number, sample, step, region, quantity, value, unit, operator, time, instrument
        ),
        [],
    )


def _rows(lines: Iterable[str], path: Path | str, errors: _Errors) -> Iterator[MeasurementRow]:
    """Validated rows of a CSV text stream (header first), errors collected in ``errors``.

    Raises
    ------
    BadInputError
        Empty file, a bad header, unreadable CSV, or not UTF-8 (from the stream).
    """
    reader = csv.reader(lines)
    try:
        first = next(reader, None)
    except csv.Error as exc:
        raise BadInputError(f"{path}: not a readable CSV file ({exc})") from None
    except UnicodeDecodeError as exc:
        raise BadInputError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    if first is None or not any(name.strip() for name in first):
        raise BadInputError(
            f"{path}: the file is empty; expected a header {','.join(REQUIRED_COLUMNS)}"
        )
    header = [name.strip().lower() for name in first]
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
    number = 1
    while True:
        try:
            fields = next(reader, None)
        except csv.Error as exc:
            raise BadInputError(f"{path}: row {number + 1}: not readable CSV ({exc})") from None
        except UnicodeDecodeError:
            raise BadInputError(f"{path}: row {number + 1}: not UTF-8 text") from None
        if fields is None:
            return
        number += 1
        if not any(item.strip() for item in fields):
            continue  # blank line
        if len(fields) != len(header):
            errors.add(number, f"has {len(fields)} fields, the header has {len(header)}")
            continue
        parsed, reasons = _parse_row(number, dict(zip(header, fields, strict=True)))
        for reason in reasons:
            errors.add(number, reason)
        if parsed is not None:
            yield parsed


def _text(data: bytes, path: Path | str) -> str:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BadInputError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    if not text.strip():
        raise BadInputError(
            f"{path}: the file is empty; expected a header {','.join(REQUIRED_COLUMNS)}"
        )
    return text


def parse_measurements_csv(data: bytes, path: Path | str = "<csv>") -> list[MeasurementRow]:
    """Validate a measurements CSV held in memory and return its rows.

    Parameters
    ----------
    data
        The file's bytes (UTF-8, optionally with a byte-order mark).
    path
        Shown in messages.

    Raises
    ------
    BadInputError
        The file is empty, not UTF-8, has wrong columns, or any row is bad (duplicates
        included); the message lists every bad row with its number and reason.
    """
    text = _text(data, path)
    errors = _Errors()
    rows: list[MeasurementRow] = []
    seen: dict[tuple[str, int, str, str, dt.datetime | None], int] = {}
    for parsed in _rows(io.StringIO(text, newline=""), path, errors):
        first = seen.setdefault(parsed.key(), parsed.row)
        if first != parsed.row:
            errors.add(parsed.row, f"duplicate of row {first}")
            continue
        rows.append(parsed)
    if errors.total:
        _raise(errors.listed, path, errors.total)
    if not rows:
        raise BadInputError(f"{path}: no measurement rows after the header")
    return rows


def _staged(key: str, row: MeasurementRow, now: dt.datetime) -> dict[str, Any]:
    return {
        "import_key": key,
        "row": row.row,
        "sample": row.sample,
        "step": row.step,
        "region": row.region,
        "quantity": row.quantity,
        "value": row.value,
        "unit": row.unit,
        "operator": row.operator,
        "time": row.time,
        "instrument": row.instrument,
        "created_at": now,
    }


def _stage(db: Database, path: Path, key: str) -> None:
    """Validate the file row by row and stage its rows in chunks (one transaction each).

    Raises
    ------
    BadInputError
        As :func:`parse_measurements_csv`, except duplicates (checked in SQL later).
    """
    errors = _Errors()
    staged = 0
    now = dt.datetime.now(dt.UTC)
    chunk: list[dict[str, Any]] = []
    try:
        # newline="": lines end at \n, \r or \r\n, untranslated, as the csv module wants
        with path.open(encoding="utf-8-sig", errors="strict", newline="") as lines:
            for row in _rows(lines, path, errors):
                if errors.total:
                    continue  # the file fails: check the rest, stage nothing more
                chunk.append(_staged(key, row, now))
                if len(chunk) >= CHUNK_ROWS:
                    _write_chunk(db, chunk)
                    staged += len(chunk)
                    chunk = []
    except OSError as exc:
        raise BadInputError(f"cannot read {path}: {exc.strerror}") from None
    if errors.total:
        _raise(errors.listed, path, errors.total)
    if chunk:
        _write_chunk(db, chunk)
        staged += len(chunk)
    if not staged:
        raise BadInputError(f"{path}: no measurement rows after the header")


def _write_chunk(db: Database, chunk: list[dict[str, Any]]) -> None:
    with db.write() as session:
        session.execute(insert(ImportRow), chunk)


def _drop_staged(db: Database, key: str | None) -> None:
    """Delete this import's staged rows (``key``) and any older than a day, a chunk per
    transaction (one DELETE of 10⁵ rows would hold the write lock for seconds)."""
    stale = dt.datetime.now(dt.UTC) - STALE_STAGING
    condition = ImportRow.created_at < stale
    if key is not None:
        condition = or_(ImportRow.import_key == key, condition)
    while True:
        with db.write() as session:
            chunk = select(ImportRow.id).where(condition).limit(CHUNK_ROWS).scalar_subquery()
            deleted = session.connection().execute(delete(ImportRow).where(ImportRow.id.in_(chunk)))
        if not deleted.rowcount:
            return


def _check_staged(session: Session, key: str, create: bool) -> tuple[list[tuple[int, str]], int]:
    """Errors of the staged file found in SQL: (first errors by row, how many)."""
    s = ImportRow
    listed: list[tuple[int, str]] = []
    total = 0
    first = (
        func.min(s.row)
        .over(partition_by=(s.sample, s.step, s.region, s.quantity, s.time))
        .label("first")
    )
    ranked = select(s.row, first).where(s.import_key == key).subquery()
    repeated = ranked.c.row != ranked.c.first
    total += session.scalar(select(func.count()).select_from(ranked).where(repeated)) or 0
    listed += [
        (int(row), f"duplicate of row {int(original)}")
        for row, original in session.execute(
            select(ranked.c.row, ranked.c.first)
            .where(repeated)
            .order_by(ranked.c.row)
            .limit(MAX_LISTED_ERRORS)
        )
    ]
    if not create:
        unknown = (
            select(s.row, s.sample)
            .outerjoin(Sample, Sample.label == s.sample)
            .where(s.import_key == key, Sample.id.is_(None))
        )
        total += session.scalar(select(func.count()).select_from(unknown.subquery())) or 0
        listed += [
            (int(row), f"unknown sample {label!r} (register it, or pass --create-in BATCH)")
            for row, label in session.execute(unknown.order_by(s.row).limit(MAX_LISTED_ERRORS))
        ]
    more, count = _stored(session, key, sa_true())
    return sorted(listed + more)[:MAX_LISTED_ERRORS], total + count


def _stored(
    session: Session, key: str, among: ColumnElement[bool]
) -> tuple[list[tuple[int, str]], int]:
    """Staged rows that are readings already stored (among ``among``): errors, count."""
    s = ImportRow
    m = Measurement
    stored = (
        select(s.row, func.min(m.id).label("id"))
        .join(Sample, Sample.label == s.sample)
        .join(
            m,
            and_(
                among,
                m.sample_id == Sample.id,
                m.step == s.step,
                m.region == s.region,
                m.quantity == s.quantity,
                or_(s.time.is_(None), m.time == s.time),
            ),
        )
        .where(s.import_key == key)
        .group_by(s.row)
    )
    total = session.scalar(select(func.count()).select_from(stored.subquery())) or 0
    listed = [
        (
            int(row),
            f"already in the database (measurement {int(mid)}); give a time for a repeat "
            "reading, or correct the stored one instead of re-importing",
        )
        for row, mid in session.execute(stored.order_by(s.row).limit(MAX_LISTED_ERRORS))
    ]
    return listed, total


def import_measurements(
    db: Database, path: Path, actor: Actor, create_in_batch: str | None = None
) -> ImportResult:
    """Validate and import a measurements CSV: all rows or none (module docstring).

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
    path = Path(path)
    key = uuid.uuid4().hex
    try:
        if create_in_batch is not None:
            with db.read() as session:
                get_batch(session, create_in_batch)  # an unknown batch fails before the parse
        _drop_staged(db, None)
        _stage(db, path, key)
        try:
            digest = sha256_file(path)
        except OSError as exc:
            raise BadInputError(f"cannot read {path}: {exc.strerror}") from None
        # the whole file is checked outside the write lock; the move's transaction checks
        # again only against readings stored since (another station, meanwhile)
        with db.read() as session:
            since = session.scalar(select(func.max(Measurement.id))) or 0
            errors, total = _check_staged(session, key, create_in_batch is not None)
        if total:
            _raise(errors, path, total)
        with db.write() as session:
            return _move(db, session, path, key, digest, actor, create_in_batch, since)
    finally:
        _drop_staged(db, key)


def _move(
    db: Database,
    session: Session,
    path: Path,
    key: str,
    digest: str,
    actor: Actor,
    create_in_batch: str | None,
    since_id: int,
) -> ImportResult:
    """Move the checked staged file into ``measurement`` (one transaction), unless a
    reading stored after measurement ``since_id`` clashes with it."""
    s = ImportRow
    errors, total = _stored(session, key, Measurement.id > since_id)
    if total:
        _raise(errors, path, total)
    labels = session.scalars(select(s.sample).where(s.import_key == key).distinct()).all()
    known = set(session.scalars(select(Sample.label).where(Sample.label.in_(labels))).all())
    created = 0
    if create_in_batch is not None:
        batch = get_batch(session, create_in_batch)
        for label in sorted(set(labels) - known):
            session.add(
                Sample(label=label, batch=batch, operator=actor.operator, station=actor.station)
            )
            created += 1
        session.flush()
    now = dt.datetime.now(dt.UTC)
    stamp = literal(now, UTCDateTime())
    columns = (
        "sample_id",
        "step",
        "quantity",
        "region",
        "value",
        "unit",
        "instrument",
        "operator",
        "station",
        "time",
        "recorded_at",
        "source",
        "note",
    )
    rows = (
        select(
            Sample.id,
            s.step,
            s.quantity,
            s.region,
            s.value,
            s.unit,
            s.instrument,
            func.coalesce(s.operator, literal(actor.operator)),
            literal(actor.station),
            func.coalesce(s.time, stamp),
            stamp,
            literal(f"csv:{digest}"),
            literal(""),
        )
        .join(Sample, Sample.label == s.sample)
        .where(s.import_key == key)
        .order_by(s.id)  # staged in row order: the primary key, no sort
    )
    moved = session.scalar(select(func.count()).select_from(s).where(s.import_key == key)) or 0
    session.execute(
        insert(Measurement).from_select([getattr(Measurement, c) for c in columns], rows)
    )
    stored = db.store.put_file(path)
    assert stored == digest
    if session.get(StoredFile, digest) is None:
        session.add(
            StoredFile(
                sha256=digest,
                kind="measurements-csv",
                size=path.stat().st_size,
                original_name=path.name,
            )
        )
    record_event(
        session,
        actor,
        "measurements.imported",
        {"file": path.name, "sha256": digest, "rows": moved, "created_samples": created},
    )
    logger.info("imported %d rows of %s (%d samples created)", moved, path, created)
    return ImportResult(moved, len(labels), created, digest)
