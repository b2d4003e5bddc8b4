"""One sample's page: its design, scan, evaluation, deviation map and shells (Figure 3).

`sample_record` gathers what the database holds about a sample (its design, its latest
evaluated scan, its Table 1 row); `sample_page` redraws the evaluation from the stored
scan file, the stored pose and the target, and lays it out with the design's target,
folded (origamized) mesh and irradiation bitmap as the paper's Figure 3. The deviation is
measured again in the stored pose rather than read from the map, so the page is exact;
it is checked against the stored mean. Nothing is stored twice and nothing prints.
"""

from __future__ import annotations

import io
import json
import logging
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session

from pmt_lab.db.models import Design, Evaluation, Scan, StoredFile
from pmt_lab.db.store import FileStore
from pmt_lab.errors import BadInputError, WorkFailedError
from pmt_lab.records import BUILTIN_TARGET_NAMES, evaluation_fields, resolve_sample
from pmt_lab.reports.tables import REGIONS, specimen_values
from pmt_lab.steps import DIMENSION_STEPS

if TYPE_CHECKING:
    import trimesh
    from matplotlib.figure import Figure

    from pmt_lab.evaluation.pipeline import EvaluationResult

logger = logging.getLogger(__name__)

#: Relative disagreement between the redrawn and the stored mean deviation that is
#: reported as a warning (a different program version or target would cause it).
REDRAW_TOLERANCE = 1e-3


@dataclass(frozen=True)
class SampleRecord:
    """What the database holds about one sample (plain values, no session needed).

    Attributes
    ----------
    sample_id, label, batch, status : int, str, str, str
      The sample.
    design : dict or None
      The sample's Design row: ``id``, ``target``, ``perimeter``, ``printer``,
      ``shrink_ratios``, ``parameters``, ``files`` (role → sha256), ``target_mesh_hash``.
    scans : int
      Scans stored for the sample.
    scan : dict or None
      The evaluated scan shown: ``id``, ``file_sha256``, ``file_name``, ``vertices``,
      ``faces``, ``created_at``.
    evaluation : dict or None
      Its latest evaluation: ``id``, ``target``, ``target_mesh_hash``, ``pose``,
      ``diagonal_mm``, mean/max deviation in mm and %, ``rms_deviation_mm``, ``shells``,
      ``files``, ``created_at``.
    table1 : dict
      Length by step name then region (``irr``/``non``), mm; steps not measured absent.
    """

    sample_id: int
    label: str
    batch: str
    status: str
    design: dict[str, Any] | None
    scans: int
    scan: dict[str, Any] | None
    evaluation: dict[str, Any] | None
    table1: dict[str, dict[str, float]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "sample_id": self.sample_id,
            "sample": self.label,
            "batch": self.batch,
            "status": self.status,
            "design": self.design,
            "scans": self.scans,
            "scan": self.scan,
            "evaluation": self.evaluation,
            "table1": self.table1,
        }


def _original_name(session: Session, sha256: str | None) -> str:
    if sha256 is None:
        return ""
    row = session.get(StoredFile, sha256)
    return "" if row is None else row.original_name


def sample_record(session: Session, ref: str, evaluation_id: int | None = None) -> SampleRecord:
    """Collect a sample's design, latest (or chosen) evaluated scan and Table 1 row.

    Parameters
    ----------
    session
        An open session.
    ref
        Sample label or numeric id.
    evaluation_id
        Show this evaluation (it must belong to the sample) instead of the latest.

    Raises
    ------
    BadInputError
        No such sample, or ``evaluation_id`` is not one of its evaluations.
    """
    sample = resolve_sample(session, ref)
    design = None
    if sample.design_id is not None:
        d = session.get(Design, sample.design_id)
        assert d is not None
        design = {
            "id": d.id,
            "target": d.target,
            "perimeter": (d.parameters or {}).get("perimeter"),
            "printer": d.printer_profile,
            "shrink_ratios": d.shrink_ratios,
            "parameters": d.parameters,
            "files": d.files,
            "target_mesh_hash": d.target_mesh_hash,
            "created_at": d.created_at.isoformat(),
        }
    scans = session.scalars(select(Scan.id).where(Scan.sample_id == sample.id)).all()
    query = (
        select(Evaluation, Scan)
        .join(Scan, Evaluation.scan_id == Scan.id)
        .where(Scan.sample_id == sample.id)
        .order_by(Evaluation.created_at.desc(), Evaluation.id.desc())
    )
    if evaluation_id is not None:
        query = query.where(Evaluation.id == evaluation_id)
    found = session.execute(query).first()
    if evaluation_id is not None and found is None:
        raise BadInputError(f"sample {sample.label} has no evaluation {evaluation_id}")
    scan = evaluation = None
    if found is not None:
        e, s = found
        scan = {
            "id": s.id,
            "file_sha256": s.file_sha256,
            "file_name": _original_name(session, s.file_sha256),
            "vertices": s.vertex_count,
            "faces": s.face_count,
            "created_at": s.created_at.isoformat(),
        }
        evaluation = {"id": e.id, **evaluation_fields(e)}
    lengths = specimen_values(session, "length").get(sample.label, {})
    table1: dict[str, dict[str, float]] = {}
    for step in DIMENSION_STEPS:
        row = {r: lengths[(step.number, r)] for r in REGIONS if (step.number, r) in lengths}
        if row:
            table1[step.name] = row
    return SampleRecord(
        sample.id,
        sample.label,
        sample.batch.label,
        sample.status,
        design,
        len(scans),
        scan,
        evaluation,
        table1,
    )


def table1_cells(record: SampleRecord) -> list[list[str]]:
    """The sample's Table 1 row as text cells: header of steps, then irr and non lines."""
    head = ["length (mm)"] + [f"{s.number} {s.name}" for s in DIMENSION_STEPS]
    rows = [head]
    for region in REGIONS:
        cells = [region]
        for step in DIMENSION_STEPS:
            value = record.table1.get(step.name, {}).get(region)
            cells.append("–" if value is None else f"{value:.2f}")
        rows.append(cells)
    return rows


def _read_mesh(store: FileStore, sha256: str, name: str) -> trimesh.Trimesh:
    import trimesh

    suffix = Path(name).suffix.lower() or ".ply"
    loaded = trimesh.load(
        io.BytesIO(store.read_bytes(sha256)), file_type=suffix[1:], force="mesh", process=False
    )
    assert isinstance(loaded, trimesh.Trimesh)
    return loaded


def _target_mesh(session: Session, store: FileStore, record: SampleRecord) -> trimesh.Trimesh:
    """The evaluation's target: its stored file, the built-in surface, or the design's."""
    import trimesh

    evaluation = record.evaluation
    assert evaluation is not None
    if evaluation["target_mesh_hash"]:
        sha = evaluation["target_mesh_hash"]
        return _read_mesh(store, sha, _original_name(session, sha))
    if evaluation["target"] in BUILTIN_TARGET_NAMES:
        from pmt_lab.design.targets import builtin_target

        built = builtin_target(evaluation["target"])
        return trimesh.Trimesh(built.vertices, built.faces, process=False)
    if record.design is not None and record.design["target_mesh_hash"]:
        return _read_mesh(store, record.design["target_mesh_hash"], "target.ply")
    raise WorkFailedError(
        f"evaluation {evaluation['id']} of sample {record.label}: its target "
        f"{evaluation['target']!r} was not stored and is not a built-in surface"
    )


def _folded_mesh(store: FileStore, design: dict[str, Any]) -> trimesh.Trimesh | None:
    """The design's folded (origamized) state from its FOLD file's folded frame."""
    import trimesh

    sha = (design.get("files") or {}).get("fold")
    if not sha:
        return None
    fold = json.loads(store.read_bytes(sha))
    frames = fold.get("file_frames") or []
    if not frames:
        return None
    vertices = np.asarray(frames[0]["vertices_coords"], dtype=np.float64)
    polygons = fold["faces_vertices"]
    # FOLD faces are polygons; fan-triangulate them for the render.
    triangles = [(p[0], p[i], p[i + 1]) for p in polygons for i in range(1, len(p) - 1)]
    return trimesh.Trimesh(vertices, np.asarray(triangles, dtype=np.int64), process=False)


def _pattern(store: FileStore, design: dict[str, Any]) -> NDArray[np.bool_] | None:
    from PIL import Image

    sha = (design.get("files") or {}).get("png")
    if not sha:
        return None
    with Image.open(io.BytesIO(store.read_bytes(sha))) as image:
        return np.asarray(image.convert("1"), dtype=bool)


def redraw_evaluation(session: Session, store: FileStore, record: SampleRecord) -> EvaluationResult:
    """Measure the stored scan again in its stored pose against its target.

    Raises
    ------
    BadInputError
        The sample has no evaluated scan.
    WorkFailedError
        A stored file is missing from the file store.
    """
    from pmt_lab.evaluation import evaluate
    from pmt_lab.evaluation.registration import Pose

    scan, evaluation = record.scan, record.evaluation
    if scan is None or evaluation is None:
        raise no_scan_error(record)
    target = _target_mesh(session, store, record)
    pose = Pose(
        np.asarray(evaluation["pose"]["rotation"], dtype=np.float64),
        np.asarray(evaluation["pose"]["translation"], dtype=np.float64),
    )
    suffix = Path(scan["file_name"]).suffix.lower() or ".stl"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"scan-{scan['id']}{suffix}"
        path.write_bytes(store.read_bytes(scan["file_sha256"]))
        result = evaluate(path, target, pose=pose, allow_mismatch=True)
    stored = evaluation["mean_deviation_mm"]
    if abs(result.stats.mean_mm - stored) > REDRAW_TOLERANCE * max(stored, 1e-9):
        logger.warning(
            "sample %s: redrawn mean deviation %.4f mm differs from the stored %.4f mm",
            record.label,
            result.stats.mean_mm,
            stored,
        )
    return result


def no_scan_error(record: SampleRecord) -> BadInputError:
    """The message for a sample that has nothing to show yet."""
    if record.scans:
        what = f"has {record.scans} scan(s) but no evaluation"
    else:
        what = "has no scan yet"
    return BadInputError(
        f"sample {record.label} {what}: evaluate one with "
        f"`pmt-lab evaluate SCAN TARGET --sample {record.label}`"
    )


def sample_page(
    session: Session, store: FileStore, record: SampleRecord
) -> tuple[Figure, EvaluationResult]:
    """The Figure-3 page of a sample with an evaluated scan.

    Returns
    -------
    figure : matplotlib.figure.Figure
      Panels (a) target, (b) origamized mesh, (c) irradiation pattern, (d) scan with its
      deviation map, then the deviation row and the Table 1 row.
    result : EvaluationResult
      The redrawn evaluation (for the maps and the shell plot).
    """
    from pmt_lab.evaluation.figures import DeviationRow, sample_figure

    result = redraw_evaluation(session, store, record)
    design = record.design
    folded = _folded_mesh(store, design) if design else None
    pattern = _pattern(store, design) if design else None
    perimeter = str(design["perimeter"]) if design and design["perimeter"] else "-"
    target_name = str((record.evaluation or {}).get("target", "-"))
    row = DeviationRow.from_result(record.label, target_name, perimeter, result)
    title = f"sample {record.label} ({record.batch}): {target_name}, {perimeter} perimeter"
    figure = sample_figure(
        result.target_mesh,
        folded,
        pattern,
        result,
        title=title,
        row=row,
        table1=table1_cells(record),
    )
    return figure, result
