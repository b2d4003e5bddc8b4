"""Coupon scans and forward-model calibrations in the sample database.

A coupon sample carries one scan per coupon of the coupon plate: the STL in the file
store, a ``scan`` row, and a ``coupon.scanned`` event naming the coupon. ``pmt-lab
calibrate model`` reads them, fits the material model
(:func:`pmt_lab.morph.calibrate.fit_material`) and stores the result as a
``model_calibration`` row of the samples' batch with a ``model.calibrated`` event per
sample. Designs and morphs of that batch then use the newest row
(:func:`newest_calibration`) unless told ``--model paper``.

Computed from rows, never stored twice; no simulator, no CLI.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import select

from pmt_lab.db.models import Batch, Event, ModelCalibration, Sample, Scan
from pmt_lab.db.repository import Actor, record_event, store_file
from pmt_lab.errors import BadInputError

if TYPE_CHECKING:
    from pmt_lab.db import Database
    from pmt_lab.morph.calibrate import CalibrationFit
    from pmt_lab.morph.material import MaterialModel

logger = logging.getLogger(__name__)

SCANNED = "coupon.scanned"
CALIBRATED = "model.calibrated"


@dataclass
class CouponScanRecord:
    """One stored coupon scan.

    Attributes
    ----------
    sample
        Sample label.
    coupon
        Coupon name.
    scan_id
        ``scan`` row.
    data
        The STL's bytes.
    name
        The file's original name.
    """

    sample: str
    coupon: str
    scan_id: int
    data: bytes
    name: str


def store_coupon_scan(
    db: Database, actor: Actor, sample: Sample, coupon: str, path: str | Path
) -> int:
    """Keep a coupon's scan with its sample; return the scan's id.

    The file's content goes into the file store (a later move or edit of the file
    changes nothing); the event names the coupon.
    """
    import trimesh

    from pmt_lab.design.coupons import COUPON_NAMES

    if coupon not in COUPON_NAMES:
        raise BadInputError(f"unknown coupon {coupon!r}: the plate has {', '.join(COUPON_NAMES)}")
    file = Path(path)
    try:
        data = file.read_bytes()
        mesh: Any = trimesh.load(file, force="mesh")
    except (OSError, ValueError) as exc:
        raise BadInputError(f"coupon {coupon}: cannot read the scan {file}: {exc}") from None
    if len(getattr(mesh, "vertices", [])) < 50:
        raise BadInputError(
            f"coupon {coupon}: {file} is not a readable scan mesh (fewer than 50 vertices)"
        )
    with db.write() as session:
        digest = store_file(session, db.store, data, "coupon-scan", file.name)
        scan = Scan(
            sample_id=sample.id,
            file_sha256=digest,
            vertex_count=len(mesh.vertices),
            face_count=len(mesh.faces),
            operator=actor.operator,
            station=actor.station,
        )
        session.add(scan)
        session.flush()
        record_event(
            session,
            actor,
            SCANNED,
            {"coupon": coupon, "scan_id": scan.id, "sha256": digest, "file": file.name},
            sample_id=sample.id,
        )
        return scan.id


def coupon_scans(db: Database, sample_ids: list[int]) -> tuple[list[CouponScanRecord], int]:
    """The newest scan of every coupon of these samples, and their batch id.

    Raises
    ------
    BadInputError
        The samples belong to different batches, or have no coupon scans.
    """
    out: dict[tuple[str, str], CouponScanRecord] = {}
    with db.read() as session:
        samples = [session.get(Sample, i) for i in sample_ids]
        batches = {s.batch_id for s in samples if s is not None}
        if len(batches) != 1:
            labels = ", ".join(s.label for s in samples if s is not None)
            raise BadInputError(
                f"samples {labels} belong to {len(batches)} batches: calibrate one batch at a time"
            )
        for sample in samples:
            assert sample is not None
            events = session.scalars(
                select(Event)
                .where(Event.sample_id == sample.id, Event.kind == SCANNED)
                .order_by(Event.id)
            )
            for event in events:
                coupon = str(event.payload["coupon"])
                data = db.store.read_bytes(str(event.payload["sha256"]))
                out[(sample.label, coupon)] = CouponScanRecord(
                    sample.label,
                    coupon,
                    int(event.payload["scan_id"]),
                    data,
                    str(event.payload.get("file", "")),
                )
        if not out:
            labels = ", ".join(s.label for s in samples if s is not None)
            raise BadInputError(
                f"samples {labels} have no coupon scans: give them with "
                "--scan COUPON=FILE (one per coupon of the plate)"
            )
        return list(out.values()), batches.pop()


def store_calibration(
    db: Database,
    actor: Actor,
    fit: CalibrationFit,
    batch_id: int,
    samples: list[tuple[int, str]],
    extra: dict[str, Any] | None = None,
) -> int:
    """Store a fitted calibration for ``batch_id`` and return its id (its material
    model's ``source`` becomes ``calibration ID``)."""
    with db.write() as session:
        row = ModelCalibration(
            batch_id=batch_id,
            material=fit.material.record(),
            parameters=fit.parameters,
            residuals={
                "coupons": [
                    {
                        "coupon": r.coupon,
                        "mean_deviation_mm": r.mean_deviation_mm,
                        "rms_deviation_mm": r.rms_deviation_mm,
                        "points": r.points,
                        "start_mean_deviation_mm": r.paper_mean_deviation_mm,
                    }
                    for r in fit.residuals
                ],
                "sigma_mm": fit.sigma_mm,
                "iterations": fit.iterations,
                **(extra or {}),
            },
            samples={"labels": [label for _, label in samples]},
            operator=actor.operator,
            station=actor.station,
        )
        session.add(row)
        session.flush()
        row.material = {**fit.material.record(), "source": f"calibration {row.id}"}
        for sample_id, _ in samples:
            record_event(
                session,
                actor,
                CALIBRATED,
                {"calibration_id": row.id, "parameters": fit.parameters},
                sample_id=sample_id,
            )
        return row.id


def newest_calibration(
    db: Database, batch: str | int | None = None
) -> tuple[int, MaterialModel, str] | None:
    """The newest forward-model calibration of ``batch`` (label or id; None: of any
    batch), as (id, material model, batch label), or None when there is none."""
    from pmt_lab.morph.material import material_from_record

    with db.read() as session:
        query = select(ModelCalibration).order_by(ModelCalibration.id.desc())
        if batch is not None:
            if isinstance(batch, int):
                batch_id: int | None = batch
            else:
                found = session.scalars(select(Batch).where(Batch.label == batch)).first()
                if found is None:
                    raise BadInputError(f"no batch {batch!r} in the database")
                batch_id = found.id
            query = query.where(ModelCalibration.batch_id == batch_id)
        row = session.scalars(query).first()
        if row is None:
            return None
        label = ""
        if row.batch_id is not None:
            found_batch = session.get(Batch, row.batch_id)
            label = found_batch.label if found_batch is not None else ""
        where = f"calibration {row.id} in the database"
        return row.id, material_from_record(dict(row.material), where), label
