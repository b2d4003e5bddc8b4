"""Designs, scans and evaluations stored with a sample: the one path every caller takes.

``pmt-lab design --sample``, ``pmt-lab evaluate --sample``, the dry run and the
protocol's scan step (through :class:`pmt_lab.station.StationEvaluator`) all store their
results here, so a design or an evaluation looks the same in the database whoever made
it: a row that keeps the parameters and numbers, its files in the content-addressed file
store (rows keep the sha256), and an event in the sample's history. Nothing here
computes a design or an evaluation, and nothing here prints.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from pmt_lab.db import Database
from pmt_lab.db.models import Design, Evaluation, Sample, Scan
from pmt_lab.db.repository import Actor, find_sample, record_event, store_file
from pmt_lab.errors import BadInputError

if TYPE_CHECKING:
    from pmt_lab.design.pipeline import Design as DesignResult
    from pmt_lab.evaluation.pipeline import EvaluationResult

logger = logging.getLogger(__name__)

#: Built-in target names (kept here so that resolving one needs no design import).
BUILTIN_TARGET_NAMES = ("dome", "saddle", "gyroid")


def resolve_sample(session: Session, ref: str) -> Sample:
    """The sample a person named: by label, else by numeric database id.

    Parameters
    ----------
    session
        An open session.
    ref
        A sample label (``S-01``) or the integer id the dry run prints (``sample_id``).

    Raises
    ------
    BadInputError
        No sample has this label or id.
    """
    sample = find_sample(session, ref)
    if sample is None and ref.strip().isdecimal():
        sample = session.get(Sample, int(ref))
    if sample is None:
        raise BadInputError(
            f"no sample {ref!r} (label or id) in the database; list them with "
            "`pmt-lab samples list` or register one with `pmt-lab samples create`"
        )
    return sample


def check_sample(db: Database, ref: str) -> tuple[int, str]:
    """Resolve a sample before long work starts; return its id and label."""
    with db.read() as session:
        sample = resolve_sample(session, ref)
        return sample.id, sample.label


def _store_paths(
    session: Session, db: Database, files: Mapping[str, str | None], prefix: str
) -> dict[str, str]:
    return {
        role: store_file(session, db.store, Path(p).read_bytes(), f"{prefix}-{role}", Path(p).name)
        for role, p in files.items()
        if p
    }


def mesh_ply_bytes(vertices: Any, faces: Any) -> bytes:
    """A binary PLY of a mesh (for the target mesh kept with a design)."""
    import trimesh

    buffer = io.BytesIO()
    trimesh.Trimesh(vertices, faces, process=False).export(buffer, file_type="ply")
    return buffer.getvalue()


def store_design(
    db: Database,
    actor: Actor,
    result: DesignResult,
    files: Mapping[str, str | None],
    *,
    sample_id: int | None,
    perimeter: str,
) -> int:
    """Store a finished design, its files and its target mesh; attach it to a sample.

    Parameters
    ----------
    db
        The sample database and its file store.
    actor
        Operator and station recorded with the row.
    result
        The design (``pmt_lab.design.pipeline.design``).
    files
        The written files by role (``png``, ``fold``, ``svg``, ``job``, ``report``), as
        returned by ``pmt_lab.design.exports.write_all``.
    sample_id
        Sample to attach the design to (it becomes the sample's design), or ``None`` to
        store the design alone.
    perimeter
        Perimeter mode, for the sample's event.

    Returns
    -------
    design_id : int
        The new Design row's id.
    """
    target = result.target
    return store_design_files(
        db,
        actor,
        target.name,
        mesh_ply_bytes(target.vertices, target.faces),
        result.parameters.printer,
        files,
        sample_id=sample_id,
        perimeter=perimeter,
    )


def store_design_files(
    db: Database,
    actor: Actor,
    target_name: str,
    target_ply: bytes | None,
    printer: str,
    files: Mapping[str, str | None],
    *,
    sample_id: int | None,
    perimeter: str | None,
) -> int:
    """Store a design from its written files (what a design worker process hands back).

    Parameters
    ----------
    db, actor
        As in :func:`store_design`.
    target_name
        The target's name (built-in name or file stem).
    target_ply
        The target mesh as PLY bytes (:func:`mesh_ply_bytes`), kept in the file store so
        evaluations can use the exact mesh, or ``None``.
    printer
        Printer profile name the job was written for.
    files
        The written files by role; ``report`` (design.json) is required.
    sample_id, perimeter
        As in :func:`store_design`.

    Returns
    -------
    design_id : int
    """
    if not files.get("report"):
        raise BadInputError("a stored design needs its design.json (files['report'])")
    report = json.loads(Path(str(files["report"])).read_text(encoding="utf-8"))
    parameters = report.get("parameters", {})
    with db.write() as session:
        sample = None
        if sample_id is not None:
            sample = session.get(Sample, sample_id)
            if sample is None:
                raise BadInputError(f"no sample with id {sample_id} in the database")
        hashes = _store_paths(session, db, files, "design")
        mesh_hash = (
            store_file(session, db.store, target_ply, "design-target", f"{target_name}.ply")
            if target_ply is not None
            else None
        )
        row = Design(
            target=target_name,
            target_mesh_hash=mesh_hash,
            parameters=parameters,
            shrink_ratios=report.get("shrink_ratios", {}),
            printer_profile=printer,
            files=hashes,
            operator=actor.operator,
            station=actor.station,
        )
        session.add(row)
        session.flush()
        if sample is not None:
            sample.design_id = row.id
        record_event(
            session,
            actor,
            "design.attached" if sample is not None else "design.created",
            {
                "design_id": row.id,
                "target": target_name,
                "perimeter": perimeter or parameters.get("perimeter"),
                "files": hashes,
            },
            sample_id=sample_id,
        )
        logger.info("stored design %d (%s) for sample %s", row.id, target_name, sample_id)
        return row.id


def find_design_by_report(db: Database, report_path: str | Path) -> int | None:
    """The stored design whose design.json has exactly these bytes (newest first), or
    ``None``: how a design folder on disk is matched to its database record."""
    digest = hashlib.sha256(Path(report_path).read_bytes()).hexdigest()
    with db.read() as session:
        for row in session.scalars(select(Design).order_by(Design.id.desc())):
            if (row.files or {}).get("report") == digest:
                return int(row.id)
    return None


def record_prediction(
    db: Database, actor: Actor, design_id: int, mean_pct: float, details: Mapping[str, Any]
) -> None:
    """Keep the forward model's predicted mean deviation (% of the target's diagonal) on a
    stored design, with a ``design.predicted`` event carrying ``details`` (what predicted
    it: resolution, max deviation, convergence…)."""
    with db.write() as session:
        row = session.get(Design, design_id)
        if row is None:
            raise BadInputError(f"no design with id {design_id} in the database")
        row.predicted_deviation_pct = mean_pct
        record_event(
            session,
            actor,
            "design.predicted",
            {"design_id": design_id, "mean_deviation_pct": mean_pct, **details},
        )
    logger.info("design %d: predicted mean deviation %.2f %%", design_id, mean_pct)


def evaluation_fields(row: Evaluation) -> dict[str, Any]:
    """A stored evaluation's numbers as the ``evaluate`` JSON names them (mm, %), with its
    pose, shells, target and file hashes; callers add the ids they report."""
    return {
        "target": row.target,
        "target_mesh_hash": row.target_mesh_hash,
        "pose": row.pose,
        "diagonal_mm": row.diagonal_mm,
        "mean_deviation_mm": row.mean_deviation_mm,
        "mean_deviation_pct": row.mean_deviation_pct,
        "max_deviation_mm": row.max_deviation_mm,
        "max_deviation_pct": row.max_deviation_pct,
        "rms_deviation_mm": row.rms_deviation_mm,
        "shells": (row.shells or {}).get("shells", []),
        "files": dict(row.files or {}),
        "chirality": row.chirality,
        "created_at": row.created_at.isoformat(),
    }


def store_evaluation(
    db: Database,
    actor: Actor,
    sample_id: int,
    target: str,
    scan_path: str | Path,
    result: EvaluationResult,
    files: Mapping[str, str],
    *,
    event: bool = False,
) -> dict[str, Any]:
    """Store a scan and its evaluation with the sample, files in the file store.

    Parameters
    ----------
    db
        The sample database and its file store.
    actor
        Operator and station recorded with the rows.
    sample_id
        The sample the scan belongs to.
    target
        The target as named by the caller: a built-in name or a mesh file's path (a
        file's content is stored too, so the evaluation can be redrawn later).
    scan_path
        The scan file as the scanner exported it.
    result
        The evaluation (``pmt_lab.evaluation.evaluate``).
    files
        Maps and tables written by ``pmt_lab.evaluation.maps.write_outputs``.
    event
        Also record an ``evaluation.stored`` event in the sample's history (the
        protocol's scan step records its own step events instead).

    Returns
    -------
    summary : dict
        The ``evaluate`` JSON object plus ``evaluation_id`` and ``scan_id``.
    """
    scan_file = Path(scan_path)
    with db.write() as session:
        hashes = _store_paths(session, db, files, "evaluation")
        scan_hash = store_file(session, db.store, scan_file.read_bytes(), "scan", scan_file.name)
        target_hash = None
        target_label = target
        if target not in BUILTIN_TARGET_NAMES and Path(target).is_file():
            target_label = Path(target).name  # the content is kept by hash
            target_hash = store_file(
                session, db.store, Path(target).read_bytes(), "target", Path(target).name
            )
        summary = result.as_dict(dict(files))
        scan = Scan(
            sample_id=sample_id,
            file_sha256=scan_hash,
            vertex_count=int(len(result.scan_mesh.vertices)),
            face_count=int(len(result.scan_mesh.faces)),
            operator=actor.operator,
            station=actor.station,
        )
        session.add(scan)
        session.flush()
        row = Evaluation(
            scan_id=scan.id,
            target=target_label,
            target_mesh_hash=target_hash,
            pose=summary["pose"],
            diagonal_mm=summary["diagonal_mm"],
            mean_deviation_mm=summary["mean_deviation_mm"],
            max_deviation_mm=summary["max_deviation_mm"],
            mean_deviation_pct=summary["mean_deviation_pct"],
            max_deviation_pct=summary["max_deviation_pct"],
            rms_deviation_mm=summary["rms_deviation_mm"],
            shells={"shells": summary["shells"]},
            files=hashes,
            chirality=summary.get("chirality"),
            operator=actor.operator,
            station=actor.station,
        )
        session.add(row)
        session.flush()
        summary["evaluation_id"] = row.id
        summary["scan_id"] = scan.id
        if event:
            record_event(
                session,
                actor,
                "evaluation.stored",
                {
                    "scan_id": scan.id,
                    "evaluation_id": row.id,
                    "target": target_label,
                    "mean_deviation_pct": row.mean_deviation_pct,
                    "mirrored": bool((row.chirality or {}).get("mirrored", False)),
                },
                sample_id=sample_id,
            )
        logger.info("stored scan %d and evaluation %d for sample %d", scan.id, row.id, sample_id)
    return summary
