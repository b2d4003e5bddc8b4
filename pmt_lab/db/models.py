"""SQLAlchemy 2 models of the sample database (see DESIGN.md, "Data model").

The schema changes only through Alembic migrations (``pmt_lab/db/migrations``); a test
checks that the migrated schema and these models agree. Every event and measurement
carries the operator and the station. Events are append-only: the database itself
refuses to update or delete them (triggers installed by migration 0002). A corrected
measurement is a new row that ``supersedes`` the old one; nothing is overwritten.

Values are in the station's units (mm, g, s, mW/cm², J/cm²); times are timezone-aware UTC.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import (
    JSON,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    TypeDecorator,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

#: Regions of a film: exposed (rods) and unexposed (membrane).
REGIONS = ("irr", "non")


def utcnow() -> dt.datetime:
    """Return the current time, timezone-aware UTC."""
    return dt.datetime.now(dt.UTC)


class UTCDateTime(TypeDecorator[dt.datetime]):
    """A timestamp stored as UTC and always returned timezone-aware.

    SQLite has no time zones and hands back naive values; naive input is refused, so a
    local time can never be stored as if it were UTC.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: give a timezone-aware time")
        return value.astimezone(dt.UTC)

    def process_result_value(
        self, value: dt.datetime | None, dialect: Dialect
    ) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=dt.UTC)
        return value.astimezone(dt.UTC)


class Base(DeclarativeBase):
    """Declarative base with a stable constraint naming convention."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {dt.datetime: UTCDateTime, dict[str, Any]: JSON}


class _Recorded:
    """Columns every record written by a person or a station carries."""

    operator: Mapped[str] = mapped_column(String(64))
    station: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Batch(_Recorded, Base):
    """A batch of parent film (EA/tBA) from which samples are cut."""

    __tablename__ = "batch"

    id: Mapped[int] = mapped_column(primary_key=True)
    label: Mapped[str] = mapped_column(String(64), unique=True)
    formulation: Mapped[str] = mapped_column(Text, default="")
    notes: Mapped[str] = mapped_column(Text, default="")

    samples: Mapped[list[Sample]] = relationship(back_populates="batch")


class Design(_Recorded, Base):
    """An inverse design: its target, parameters, shrink ratios and produced files."""

    __tablename__ = "design"

    id: Mapped[int] = mapped_column(primary_key=True)
    target: Mapped[str] = mapped_column(Text)
    """Built-in target name or the target file's name (any length: migration 0004)."""
    target_mesh_hash: Mapped[str | None] = mapped_column(String(64))
    parameters: Mapped[dict[str, Any]] = mapped_column(default=dict)
    shrink_ratios: Mapped[dict[str, Any]] = mapped_column(default=dict)
    printer_profile: Mapped[str] = mapped_column(String(64))
    files: Mapped[dict[str, Any]] = mapped_column(default=dict)
    """File role (png, fold, svg, job, report) → sha256 in the file store."""
    predicted_deviation_pct: Mapped[float | None] = mapped_column(Float)


class Sample(_Recorded, Base):
    """One specimen: a piece of film from a batch, carried through the protocol."""

    __tablename__ = "sample"

    id: Mapped[int] = mapped_column(primary_key=True)
    label: Mapped[str] = mapped_column(String(64), unique=True)
    batch_id: Mapped[int] = mapped_column(ForeignKey("batch.id"), index=True)
    design_id: Mapped[int | None] = mapped_column(ForeignKey("design.id"))
    status: Mapped[str] = mapped_column(String(32), default="registered")
    notes: Mapped[str] = mapped_column(Text, default="")

    batch: Mapped[Batch] = relationship(back_populates="samples")
    design: Mapped[Design | None] = relationship()


class Run(Base):
    """One execution of a protocol on a sample; its state is persisted at checkpoints."""

    __tablename__ = "run"

    id: Mapped[int] = mapped_column(primary_key=True)
    protocol: Mapped[str] = mapped_column(String(64))
    protocol_version: Mapped[str] = mapped_column(String(32))
    sample_id: Mapped[int | None] = mapped_column(ForeignKey("sample.id"), index=True)
    operator: Mapped[str] = mapped_column(String(64))
    station: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(32), default="created")
    current_step: Mapped[str | None] = mapped_column(String(64))
    state: Mapped[dict[str, Any]] = mapped_column(default=dict)
    parameters: Mapped[dict[str, Any]] = mapped_column(default=dict)
    started_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column()


class Event(Base):
    """Append-only audit log entry (the database refuses UPDATE and DELETE)."""

    __tablename__ = "event"
    __table_args__ = (Index("ix_event_run_time", "run_id", "time"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    time: Mapped[dt.datetime] = mapped_column(default=utcnow)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("run.id"))
    sample_id: Mapped[int | None] = mapped_column(ForeignKey("sample.id"), index=True)
    step: Mapped[str | None] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(64))
    payload: Mapped[dict[str, Any]] = mapped_column(default=dict)
    operator: Mapped[str] = mapped_column(String(64))
    station: Mapped[str] = mapped_column(String(64))


class Measurement(Base):
    """One reading: a length, mass, thickness, irradiance, exposure time or dose.

    ``step`` is the Table 1 step number (1–6) for dimension tracking, or a protocol step
    number for readings taken during a run. A measurement belongs to a sample or, for
    parent-film thickness readings, to a batch.
    """

    __tablename__ = "measurement"
    __table_args__ = (
        CheckConstraint("sample_id IS NOT NULL OR batch_id IS NOT NULL", name="owner"),
        CheckConstraint("region IS NULL OR region IN ('irr', 'non')", name="region"),
        Index("ix_measurement_sample_step", "sample_id", "step"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    sample_id: Mapped[int | None] = mapped_column(ForeignKey("sample.id"))
    batch_id: Mapped[int | None] = mapped_column(ForeignKey("batch.id"), index=True)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("run.id"), index=True)
    step: Mapped[int] = mapped_column(Integer)
    quantity: Mapped[str] = mapped_column(String(32))
    region: Mapped[str | None] = mapped_column(String(8))
    value: Mapped[float] = mapped_column(Float)
    unit: Mapped[str] = mapped_column(String(16))
    instrument: Mapped[str] = mapped_column(Text, default="manual")
    operator: Mapped[str] = mapped_column(String(64))
    station: Mapped[str] = mapped_column(String(64))
    time: Mapped[dt.datetime] = mapped_column(default=utcnow)
    recorded_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    source: Mapped[str] = mapped_column(Text, default="manual")
    """Where the row came from: ``manual``, ``csv:<file sha256>``, ``instrument``, ``run``."""
    supersedes_id: Mapped[int | None] = mapped_column(ForeignKey("measurement.id"))
    """The measurement this one corrects; the old row stays, marked by this link."""
    note: Mapped[str] = mapped_column(Text, default="")

    sample: Mapped[Sample | None] = relationship()


class StoredFile(Base):
    """Index of the content-addressed file store: one row per distinct file content."""

    __tablename__ = "stored_file"

    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    size: Mapped[int] = mapped_column(Integer)
    original_name: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Scan(_Recorded, Base):
    """A scanned film (STL in the file store)."""

    __tablename__ = "scan"

    id: Mapped[int] = mapped_column(primary_key=True)
    sample_id: Mapped[int | None] = mapped_column(ForeignKey("sample.id"), index=True)
    file_sha256: Mapped[str] = mapped_column(ForeignKey("stored_file.sha256"))
    vertex_count: Mapped[int] = mapped_column(Integer)
    face_count: Mapped[int] = mapped_column(Integer)


class Evaluation(_Recorded, Base):
    """Deviation of a scan from its target (see :mod:`pmt_lab.evaluation`)."""

    __tablename__ = "evaluation"

    id: Mapped[int] = mapped_column(primary_key=True)
    scan_id: Mapped[int] = mapped_column(ForeignKey("scan.id"), index=True)
    target: Mapped[str] = mapped_column(Text)
    target_mesh_hash: Mapped[str | None] = mapped_column(String(64))
    pose: Mapped[dict[str, Any]] = mapped_column(default=dict)
    diagonal_mm: Mapped[float] = mapped_column(Float)
    mean_deviation_mm: Mapped[float] = mapped_column(Float)
    max_deviation_mm: Mapped[float] = mapped_column(Float)
    mean_deviation_pct: Mapped[float] = mapped_column(Float)
    max_deviation_pct: Mapped[float] = mapped_column(Float)
    rms_deviation_mm: Mapped[float] = mapped_column(Float)
    shells: Mapped[dict[str, Any]] = mapped_column(default=dict)
    files: Mapped[dict[str, Any]] = mapped_column(default=dict)
    chirality: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    """The mirror-image check (``mirrored``, ``mirror_mean_deviation_mm``, …); NULL for
    evaluations stored before it existed (migration 0003)."""


class ImportRow(Base):
    """A validated CSV row waiting for the rest of its file (staging, migration 0004).

    A measurements import writes its file here in short chunked transactions, then
    moves the whole file into :class:`Measurement` in one transaction of set-based SQL
    and deletes its rows here: other writers wait for a chunk or for the move, never for
    the whole parse, and readers never see part of a file. Rows of an import that was
    killed stay behind under their ``import_key`` and are never read; the next import
    removes those older than a day.
    """

    __tablename__ = "import_row"
    __table_args__ = (Index("ix_import_row_import_key_sample", "import_key", "sample"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    import_key: Mapped[str] = mapped_column(String(32))
    row: Mapped[int] = mapped_column(Integer)
    sample: Mapped[str] = mapped_column(String(64))
    step: Mapped[int] = mapped_column(Integer)
    region: Mapped[str] = mapped_column(String(8))
    quantity: Mapped[str] = mapped_column(String(32))
    value: Mapped[float] = mapped_column(Float)
    unit: Mapped[str] = mapped_column(String(16))
    operator: Mapped[str | None] = mapped_column(String(64))
    time: Mapped[dt.datetime | None] = mapped_column()
    instrument: Mapped[str] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column()


class ModelCalibration(_Recorded, Base):
    """A forward-model calibration fitted to scanned coupons (``pmt-lab calibrate model``).

    ``material`` is the whole :class:`pmt_lab.morph.material.MaterialModel` record the
    fit produced; ``parameters`` the fitted ones with their standard deviations and
    units; ``residuals`` the mean deviation per coupon; ``samples`` the labels of the
    coupon samples. Designs and morphs of the batch use the newest row.
    """

    __tablename__ = "model_calibration"

    id: Mapped[int] = mapped_column(primary_key=True)
    batch_id: Mapped[int | None] = mapped_column(ForeignKey("batch.id"), index=True)
    material: Mapped[dict[str, Any]] = mapped_column(default=dict)
    parameters: Mapped[dict[str, Any]] = mapped_column(default=dict)
    residuals: Mapped[dict[str, Any]] = mapped_column(default=dict)
    samples: Mapped[dict[str, Any]] = mapped_column(default=dict)
