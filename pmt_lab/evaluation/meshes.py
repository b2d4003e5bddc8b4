"""
meshes.py
---------
Import and validation of scans and target meshes (STL, PLY, OBJ).

A scan arrives as a file from the structured-light scanner's software; before any
number is computed from it, this module makes sure it is a triangle mesh, in mm, without
NaN vertices or zero-area faces, reduced to its largest connected piece (turntable
fragments and dust are dropped), and reports what it removed. Every problem a person can
fix raises `pmt_lab.errors.BadInputError` with a message naming the file and the fault.
This module never registers, measures or draws.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pmt_lab.errors import BadInputError
from pmt_lab.evaluation.tolerances import tol

logger = logging.getLogger(__name__)

#: File types the importer reads, by suffix.
MESH_SUFFIXES = (".stl", ".ply", ".obj")


@dataclass(frozen=True)
class ImportReport:
    """What the importer found and changed in one mesh.

    Attributes
    ----------
    source : str
      File name, or ``"<mesh>"`` for a mesh object passed in.
    vertices_in, faces_in : int
      Counts as read (STL repeats each corner, so ``vertices_in`` may be 3 × faces).
    degenerate_faces : int
      Faces dropped for zero area or a repeated corner.
    components : int
      Connected pieces found after cleaning.
    faces_dropped_components : int
      Faces in pieces other than the largest, dropped.
    vertices, faces : int
      Counts of the mesh that is used.
    diagonal_mm : float
      Bounding-box diagonal of the mesh that is used, mm.
    """

    source: str
    vertices_in: int
    faces_in: int
    degenerate_faces: int
    components: int
    faces_dropped_components: int
    vertices: int
    faces: int
    diagonal_mm: float

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)


def load_mesh(path: str | Path, role: str = "scan") -> trimesh.Trimesh:
    """Read a mesh file without changing it.

    Parameters
    ----------
    path : str or Path
      An ``.stl``, ``.ply`` or ``.obj`` file.
    role : str
      ``"scan"`` or ``"target"``, used in messages.

    Returns
    -------
    mesh : trimesh.Trimesh
      The raw mesh (vertices not merged, nothing removed).

    Raises
    ------
    BadInputError
      Missing file, unknown suffix, unreadable content, no triangles.
    """
    p = Path(path)
    if not p.exists():
        raise BadInputError(f"{role} file {p} does not exist")
    if not p.is_file():
        raise BadInputError(f"{role} {p} is not a file")
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise BadInputError(
            f"{role} file {p}: unknown type {suffix or '(none)'}; expected STL, PLY or OBJ"
        )
    if p.stat().st_size == 0:
        raise BadInputError(f"{role} file {p} is empty (0 bytes)")
    try:
        fast = (
            _load_ply_triangles(p)
            if suffix == ".ply"
            else _load_stl_triangles(p)
            if suffix == ".stl"
            else None
        )
        loaded = (
            fast
            if fast is not None
            else trimesh.load(str(p), file_type=suffix[1:], force="mesh", process=False)
        )
    except Exception as exc:  # trimesh raises many types for corrupt files
        # An ImportError here is trimesh reaching for a text-encoding guesser on bytes that
        # are neither binary nor text mesh data: the file's fault, not the installation's.
        detail = "its bytes are not mesh data" if isinstance(exc, ImportError) else str(exc)
        raise BadInputError(f"{role} file {p} is not {_kind(suffix)} mesh: {detail}") from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise BadInputError(f"{role} file {p} is not {_kind(suffix)} mesh: no triangle mesh")
    if len(loaded.faces) == 0:
        points = len(loaded.vertices) or _point_count(p, suffix)
        if points:
            raise BadInputError(
                f"{role} file {p} holds {points} points but no triangles (a "
                "point cloud); export a mesh from the scanner software"
            )
        # Nothing parsed from a non-empty file: it is not what its suffix says.
        raise BadInputError(
            f"{role} file {p} is not {_kind(suffix)} mesh: nothing in its "
            f"{p.stat().st_size} bytes parses as {suffix[1:].upper()} triangles"
        )
    logger.info(
        "read %s %s: %d vertices, %d faces", role, p, len(loaded.vertices), len(loaded.faces)
    )
    return loaded


def _point_count(path: Path, suffix: str) -> int:
    """Vertices of a file that ``force="mesh"`` read as nothing (a point cloud), else 0."""
    try:
        raw = trimesh.load(str(path), file_type=suffix[1:], process=False)
    except Exception:  # only asked to word the message: unreadable means "not a cloud"
        return 0
    vertices = getattr(raw, "vertices", None)
    return len(vertices) if isinstance(raw, trimesh.PointCloud) and vertices is not None else 0


def _kind(suffix: str) -> str:
    """``"an STL"``, ``"a PLY"``, ``"an OBJ"``: the article and type for a suffix."""
    name = suffix.lstrip(".").upper()
    return f"{'an' if name[:1] in 'AEFHILMNORSX' else 'a'} {name}"


def _load_ply_triangles(path: Path) -> trimesh.Trimesh | None:
    """A triangle-only PLY straight from trimesh's parser, or None for anything else.

    ``trimesh.load`` builds a scene, copies it into one mesh and hashes its arrays: on a
    1 M-vertex scan that is 40 times the parse itself. The vertices and faces are the
    same; anything unusual (no faces, quads, polygons) goes the general way.
    """
    with path.open("rb") as fh:
        kwargs = trimesh.exchange.ply.load_ply(fh)
    v = kwargs.get("vertices")
    f = kwargs.get("faces")
    if not isinstance(v, np.ndarray) or not isinstance(f, np.ndarray):
        return None
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        return None
    return trimesh.Trimesh(vertices=v, faces=f, process=False, validate=False)


def _load_stl_triangles(path: Path) -> trimesh.Trimesh | None:
    """An STL straight from trimesh's parser, or None for anything unusual.

    As for PLY, ``trimesh.load`` would wrap the parse in a scene, copy it and hash it
    (seconds for a 1 M-vertex scan); the arrays are the same.
    """
    with path.open("rb") as fh:
        kwargs = trimesh.exchange.stl.load_stl(fh)
    v = kwargs.get("vertices")
    f = kwargs.get("faces")
    if not isinstance(v, np.ndarray) or not isinstance(f, np.ndarray):
        return None
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        return None
    return trimesh.Trimesh(vertices=v, faces=f, process=False, validate=False)


def _merged(
    vertices: NDArray[np.float64], faces: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Coincident vertices merged exactly as ``trimesh.Trimesh.merge_vertices`` does (one
    pass over a hash table: :func:`pmt_lab.evaluation.corners.merge_vertices`)."""
    from pmt_lab.evaluation.corners import merge_vertices

    return merge_vertices(vertices, faces)


def clean_mesh(
    mesh: trimesh.Trimesh, role: str = "scan", source: str = "<mesh>"
) -> tuple[trimesh.Trimesh, ImportReport]:
    """Validate a mesh and reduce it to its largest clean connected piece.

    Steps: reject empty meshes and non-finite vertices; merge coincident vertices (STL
    stores every corner separately); drop faces with a repeated corner or an area below
    ``tol.face_area``; keep the connected component with the most faces; drop
    unreferenced vertices.

    Parameters
    ----------
    mesh : trimesh.Trimesh
      Mesh as read or as built by the caller, mm.
    role : str
      ``"scan"`` or ``"target"``, used in messages.
    source : str
      Where the mesh came from, used in messages and the report.

    Returns
    -------
    cleaned : trimesh.Trimesh
      A new mesh; the input is not modified.
    report : ImportReport
      Counts before and after.

    Raises
    ------
    BadInputError
      Empty mesh, NaN or infinite coordinates, nothing left after cleaning.
    """
    # Plain arrays: arithmetic on trimesh's TrackedArray re-hashes and is several times
    # slower on a 1 M-vertex scan.
    vertices = np.asarray(mesh.vertices, dtype=np.float64).view(np.ndarray)
    faces = np.asarray(mesh.faces, dtype=np.int64).view(np.ndarray)
    if len(vertices) == 0 or len(faces) == 0:
        raise BadInputError(
            f"{role} {source} is empty: {len(vertices)} vertices, {len(faces)} faces"
        )
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise BadInputError(f"{role} {source}: faces must be triangles, got shape {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise BadInputError(f"{role} {source}: face indices out of range")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise BadInputError(
            f"{role} {source}: non-finite coordinates (NaN/inf) at vertex "
            f"{int(np.flatnonzero(bad)[0])} ({int(bad.sum())} of {len(vertices)} vertices); "
            "re-export the mesh from the scanner software"
        )
    v, f = _merged(vertices, faces)

    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    area = face_areas(v, f)
    degenerate = repeated | ~(area > tol.face_area)
    f = f[~degenerate]
    if len(f) == 0:
        raise BadInputError(f"{role} {source}: every face has zero area")

    labels, counts = face_components(f, len(v))
    keep = labels == int(np.argmax(counts))
    dropped = int(len(f) - keep.sum())
    f = f[keep]
    referenced = np.zeros(len(v), dtype=bool)
    referenced[f.ravel()] = True
    used = np.flatnonzero(referenced)  # sorted, as np.unique would give, in O(n)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    v = v[used]
    f = remap[f]
    cleaned = trimesh.Trimesh(vertices=v, faces=f, process=False, validate=False)
    report = ImportReport(
        source=source,
        vertices_in=len(vertices),
        faces_in=len(faces),
        degenerate_faces=int(degenerate.sum()),
        components=len(counts),
        faces_dropped_components=dropped,
        vertices=len(v),
        faces=len(f),
        diagonal_mm=bounding_diagonal(v),
    )
    if report.degenerate_faces or dropped:
        logger.info(
            "%s %s: dropped %d degenerate faces and %d faces in %d smaller pieces",
            role,
            source,
            report.degenerate_faces,
            dropped,
            len(counts) - 1,
        )
    return cleaned, report


def face_areas(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """Area of every triangle, mm².

    Computed one coordinate at a time from contiguous columns (the same arithmetic as
    ``|cross(b - a, c - a)| / 2`` on (m, 3) rows, about three times faster on a scan).

    Parameters
    ----------
    vertices : (v, 3) float
      Vertices, mm.
    faces : (m, 3) int
      Triangles.

    Returns
    -------
    area : (m,) float
      Triangle areas, mm².
    """
    corner = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).T)
    e1, e2 = [], []
    for i in range(3):
        column = np.ascontiguousarray(vertices[:, i], dtype=np.float64)
        start = column[corner[0]]
        e1.append(column[corner[1]] - start)
        e2.append(column[corner[2]] - start)
    nx = e1[1] * e2[2] - e1[2] * e2[1]
    ny = e1[2] * e2[0] - e1[0] * e2[2]
    nz = e1[0] * e2[1] - e1[1] * e2[0]
    return np.asarray(0.5 * np.sqrt(nx * nx + ny * ny + nz * nz), dtype=np.float64)


def face_components(
    faces: NDArray[np.int64], n_vertices: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Connected component of every face (faces sharing a vertex are connected).

    Parameters
    ----------
    faces : (m, 3) int
      Triangles.
    n_vertices : int
      Number of vertices the indices refer to.

    Returns
    -------
    labels : (m,) int
      Component index per face.
    counts : (c,) int
      Faces per component.
    """
    f = np.asanyarray(faces, dtype=np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 1], f[:, 2]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n_vertices,) * 2)
    _, vertex_labels = connected_components(graph, directed=False)
    labels = np.asarray(vertex_labels, dtype=np.int64)[f[:, 0]]
    # Compact to the components that hold faces, in label order (as np.unique), in O(n).
    per_label = np.bincount(labels)
    present = per_label > 0
    compact = (np.cumsum(present) - 1)[labels]
    return compact.astype(np.int64), per_label[present].astype(np.int64)


def bounding_diagonal(vertices: NDArray[np.float64]) -> float:
    """Length of the axis-aligned bounding-box diagonal, mm.

    Parameters
    ----------
    vertices : (n, 3) float
      Points, mm.
    """
    v = np.asanyarray(vertices, dtype=np.float64)
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def check_scale(scan: ImportReport, target: ImportReport) -> None:
    """Reject a scan whose size cannot be this target's in mm.

    The bounding-box diagonal is orientation dependent, but only by a factor below √3, so
    a ratio test with a generous band is safe before registration.

    Raises
    ------
    BadInputError
      The scan is sub-millimetre (metres), 1000× or 25.4× off (metres, inches), or
      otherwise far from the target's size.
    """
    s, t = scan.diagonal_mm, target.diagonal_mm
    if t <= 0.0:
        raise BadInputError(f"target {target.source} has zero size")
    ratio = s / t
    hint = ""
    if abs(np.log(ratio * 1000.0)) < np.log(3.0) or s < tol.min_scan_diagonal:
        hint = "; it looks like metres: scale the scan by 1000 (the station works in mm)"
    elif abs(np.log(ratio * 25.4)) < np.log(1.5):
        hint = "; it looks like inches: scale the scan by 25.4 (the station works in mm)"
    if s < tol.min_scan_diagonal or hint:
        raise BadInputError(
            f"scan {scan.source} is {s:.4g} mm across (bounding-box diagonal) against "
            f"{t:.4g} mm for the target{hint}"
        )
    r = tol.max_size_ratio
    if not (1.0 / r <= ratio <= r):
        raise BadInputError(
            f"scan {scan.source} is {s:.4g} mm across (bounding-box diagonal), the target "
            f"{target.source} {t:.4g} mm: a ratio of {ratio:.3g}, outside 1/{r:g}..{r:g}; "
            "is this a scan of this sample?"
        )
