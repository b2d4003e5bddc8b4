"""Repository functions: the only way the rest of the station reads and writes rows.

Each function works inside a session the caller opened with ``Database.write()`` or
``Database.read()``, so several of them compose into one transaction. Every record that
a person or a station makes names both (:class:`Actor`).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from pmt_lab.db.models import Batch, Event, Measurement, Sample, StoredFile, utcnow
from pmt_lab.db.store import FileStore
from pmt_lab.errors import BadInputError

SAMPLE_STATUSES = (
    "registered",
    "swelling",
    "exposed",
    "washed",
    "dried",
    "cured",
    "scanned",
    "done",
    "scrapped",
)


@dataclass(frozen=True)
class Actor:
    """Who (operator) did something where (station)."""

    operator: str
    station: str


def check_label(kind: str, label: str) -> str:
    """``label`` stripped, or a :class:`BadInputError` naming the rule it breaks."""
    label = label.strip()
    if not label or len(label) > 64 or any(c in label for c in "\n\r\t,"):
        raise BadInputError(
            f"{kind} label {label!r} must be 1–64 characters without commas, tabs or newlines"
        )
    return label


def create_batch(
    session: Session, actor: Actor, label: str, formulation: str = "", notes: str = ""
) -> Batch:
    """Register a batch of parent film; labels are unique."""
    label = check_label("batch", label)
    if find_batch(session, label) is not None:
        raise BadInputError(f"batch {label!r} already exists")
    batch = Batch(
        label=label,
        formulation=formulation,
        notes=notes,
        operator=actor.operator,
        station=actor.station,
    )
    session.add(batch)
    session.flush()
    record_event(session, actor, "batch.created", {"batch": label, "formulation": formulation})
    return batch


def find_batch(session: Session, label: str) -> Batch | None:
    """Return the batch with this label, or ``None``."""
    return session.scalars(select(Batch).where(Batch.label == label)).one_or_none()


def get_batch(session: Session, label: str) -> Batch:
    """Return the batch with this label or raise a :class:`BadInputError` naming it."""
    batch = find_batch(session, label)
    if batch is None:
        raise BadInputError(f"no batch {label!r}; register it with `pmt-lab batches create`")
    return batch


def list_batches(session: Session) -> list[tuple[Batch, int]]:
    """Return every batch with its number of samples, oldest first."""
    counts = (
        select(Sample.batch_id, func.count(Sample.id).label("n"))
        .group_by(Sample.batch_id)
        .subquery()
    )
    rows = session.execute(
        select(Batch, func.coalesce(counts.c.n, 0))
        .outerjoin(counts, counts.c.batch_id == Batch.id)
        .order_by(Batch.created_at, Batch.id)
    ).all()
    return [(batch, int(n)) for batch, n in rows]


def create_samples(
    session: Session, actor: Actor, batch: Batch, labels: Sequence[str], notes: str = ""
) -> list[Sample]:
    """Register samples cut from ``batch``; labels are unique across all batches."""
    clean = [check_label("sample", label) for label in labels]
    duplicates = sorted({label for label in clean if clean.count(label) > 1})
    if duplicates:
        raise BadInputError(f"sample labels given twice: {', '.join(duplicates)}")
    existing = session.scalars(select(Sample.label).where(Sample.label.in_(clean))).all()
    if existing:
        raise BadInputError(f"samples already exist: {', '.join(sorted(existing))}")
    samples = [
        Sample(
            label=label, batch=batch, notes=notes, operator=actor.operator, station=actor.station
        )
        for label in clean
    ]
    session.add_all(samples)
    session.flush()
    for sample in samples:
        record_event(
            session,
            actor,
            "sample.created",
            {"sample": sample.label, "batch": batch.label},
            sample_id=sample.id,
        )
    return samples


def find_sample(session: Session, label: str) -> Sample | None:
    """Return the sample with this label, or ``None``."""
    return session.scalars(select(Sample).where(Sample.label == label)).one_or_none()


def get_sample(session: Session, label: str) -> Sample:
    """Return the sample with this label or raise a :class:`BadInputError` naming it."""
    sample = find_sample(session, label)
    if sample is None:
        raise BadInputError(f"no sample {label!r}; register it with `pmt-lab samples create`")
    return sample


def list_samples(session: Session, batch: Batch | None = None) -> list[Sample]:
    """Return samples (of one batch, or all), oldest first."""
    query = select(Sample).order_by(Sample.created_at, Sample.id)
    if batch is not None:
        query = query.where(Sample.batch_id == batch.id)
    return list(session.scalars(query))


def record_event(
    session: Session,
    actor: Actor,
    kind: str,
    payload: dict[str, Any] | None = None,
    *,
    run_id: int | None = None,
    sample_id: int | None = None,
    step: str | None = None,
    time: dt.datetime | None = None,
) -> Event:
    """Append one event to the audit log (events are never changed afterwards)."""
    event = Event(
        kind=kind,
        payload=payload or {},
        run_id=run_id,
        sample_id=sample_id,
        step=step,
        time=time or utcnow(),
        operator=actor.operator,
        station=actor.station,
    )
    session.add(event)
    session.flush()
    return event


def events_for_sample(session: Session, sample: Sample) -> list[Event]:
    """Return a sample's events in time order."""
    return list(
        session.scalars(
            select(Event).where(Event.sample_id == sample.id).order_by(Event.time, Event.id)
        )
    )


def measurements_for_sample(session: Session, sample: Sample) -> list[Measurement]:
    """Return a sample's measurements by step, region, quantity and time."""
    return list(
        session.scalars(
            select(Measurement)
            .where(Measurement.sample_id == sample.id)
            .order_by(
                Measurement.step,
                Measurement.region,
                Measurement.quantity,
                Measurement.time,
                Measurement.id,
            )
        )
    )


def current_measurements(session: Session, quantity: str) -> list[tuple[str, Measurement]]:
    """Return ``(sample label, measurement)`` for every measurement not superseded."""
    superseded = select(Measurement.supersedes_id).where(Measurement.supersedes_id.is_not(None))
    rows = session.execute(
        select(Sample.label, Measurement)
        .join(Sample, Measurement.sample_id == Sample.id)
        .where(Measurement.quantity == quantity, Measurement.id.not_in(superseded))
        .order_by(Sample.label, Measurement.step, Measurement.id)
    ).all()
    return [(label, m) for label, m in rows]


def store_file(
    session: Session, store: FileStore, data: bytes, kind: str, original_name: str = ""
) -> str:
    """Put ``data`` into the file store and index it; return its sha256.

    The file is written (atomically) before the row; should the transaction roll back,
    the stored file is merely unreferenced, never half-written.
    """
    digest = store.put_bytes(data)
    if session.get(StoredFile, digest) is None:
        session.add(
            StoredFile(sha256=digest, kind=kind, size=len(data), original_name=original_name)
        )
        session.flush()
    return digest
