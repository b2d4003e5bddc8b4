"""
design_io.py
------------

Read what the forward model needs from a design folder (``pmt-lab design --out DIR``):
``design.json`` (ratios, printer grid, raster placement, target), ``design.fold`` (flat
crease pattern, its designed 3D frame, rod/membrane labels, crease classes) and
``design.png`` (the exposure bitmap as seen from above the LCD).

Frames: the *bitmap frame* is the one :func:`pmt_lab.morph.mesh.bitmap_regions` uses
(mm, x right, y up, origin at the image's lower-left corner); the design frame maps into
it by ``/ r`` (the LCD frame), the raster's centring and its optional 90° turn.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from pmt_lab.errors import BadInputError
from pmt_lab.morph.mesh import FloatArray, IntArray

logger = logging.getLogger(__name__)

SPOKES = ("near_spoke", "far_spoke")


@dataclass
class DesignInput:
    """A design folder, read and checked.

    Attributes
    ----------
    path
        The folder.
    report
        ``design.json`` content.
    flat : (n, 2) float
        Crease-pattern vertices, design frame, mm.
    folded : (n, 3) float
        Designed 3D state, mm.
    faces : (f, 3) int
        Crease-pattern triangles (counter-clockwise in ``flat``).
    edges : (e, 2) int
    material : list of str
        ``rod``, ``membrane`` or ``partial`` per edge.
    classes : list of str
        Crease class per edge.
    rod_fraction : (e,) float
    bitmap : (h, w) bool or None
        Exposure bitmap (None when the PNG is missing).
    pitch
        Pixel pitch, mm.
    rod_ratio, membrane_ratio
        The design's ratios.
    rod_width
        Rod width on the LCD, mm.
    """

    path: Path
    report: dict[str, Any]
    flat: FloatArray
    folded: FloatArray
    faces: IntArray
    edges: IntArray
    material: list[str]
    classes: list[str]
    rod_fraction: FloatArray
    bitmap: NDArray[np.bool_] | None
    pitch: float
    rod_ratio: float
    membrane_ratio: float
    rod_width: float

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(height, width) of the printer grid, pixels."""
        p = self.report["printer"]
        return int(p["height_px"]), int(p["width_px"])

    def to_bitmap_frame(self, points: FloatArray) -> FloatArray:
        """Design-frame points (k, 2) -> bitmap frame, mm (as the raster placed them)."""
        lcd = np.asanyarray(points, dtype=np.float64) / self.rod_ratio
        all_lcd = self.flat / self.rod_ratio
        centre = 0.5 * (all_lcd.min(axis=0) + all_lcd.max(axis=0))
        p = lcd - centre
        if self.report.get("raster", {}).get("rotated_90", False):
            p = np.column_stack([-p[:, 1], p[:, 0]])
        h, w = self.grid_shape
        return np.asarray(p + 0.5 * np.array([w, h]) * self.pitch)

    def outline(self) -> FloatArray:
        """The crease pattern's outline in the bitmap frame, (k, 2) mm."""
        loop = _boundary_loop(self.faces)
        return self.to_bitmap_frame(self.flat[loop])

    def rod_polylines(self) -> list[FloatArray]:
        """Rod centre lines in the bitmap frame: ``rod`` edges whole, ``partial`` edges
        over their rod fraction from the end that is not a boundary apex."""
        lines: list[FloatArray] = []
        degree = np.bincount(self.edges.reshape(-1), minlength=len(self.flat))
        for (a, b), mat, k in zip(self.edges, self.material, self.rod_fraction, strict=True):
            pa, pb = self.flat[a], self.flat[b]
            if mat == "rod":
                lines.append(np.vstack([pa, pb]))
            elif mat == "partial" and k > 0:
                # the boundary apex has the smaller degree: the rod starts at the corner
                if degree[a] < degree[b]:
                    pa, pb = pb, pa
                lines.append(np.vstack([pa, pa + k * (pb - pa)]))
        return [self.to_bitmap_frame(p) for p in lines]

    def stars(self) -> list[tuple[int, list[int]]]:
        """Interior star apexes and their spoke neighbours (counter-clockwise in flat)."""
        n = len(self.flat)
        boundary = np.zeros(n, dtype=bool)
        boundary[_boundary_loop(self.faces)] = True
        other = np.zeros(n, dtype=bool)
        nbrs: dict[int, list[int]] = {}
        for (a, b), cls in zip(self.edges.tolist(), self.classes, strict=True):
            if cls in SPOKES:
                nbrs.setdefault(a, []).append(b)
                nbrs.setdefault(b, []).append(a)
            else:
                other[a] = other[b] = True
        out = []
        for v, ring in nbrs.items():
            if other[v] or boundary[v] or len(ring) < 3:
                continue
            d = self.flat[ring] - self.flat[v]
            order = np.argsort(np.arctan2(d[:, 1], d[:, 0]))
            out.append((v, [ring[i] for i in order]))
        return out

    def designed_point(self, points_bitmap: FloatArray) -> FloatArray:
        """Designed 3D position (k, 3) of bitmap-frame points, by barycentric
        interpolation of the folded frame on the crease-pattern triangles (points
        outside the pattern take the nearest triangle's extrapolation)."""
        flat_bm = self.to_bitmap_frame(self.flat)
        tri = flat_bm[self.faces]
        centroid = tri.mean(axis=1)
        k = min(12, len(self.faces))
        _, cand = cKDTree(centroid).query(points_bitmap, k=k)
        cand = np.atleast_2d(cand)
        a, b, c = tri[cand, 0], tri[cand, 1], tri[cand, 2]
        v0, v1 = b - a, c - a
        v2 = points_bitmap[:, None, :] - a
        den = v0[..., 0] * v1[..., 1] - v0[..., 1] * v1[..., 0]
        l1 = (v2[..., 0] * v1[..., 1] - v2[..., 1] * v1[..., 0]) / den
        l2 = (v0[..., 0] * v2[..., 1] - v0[..., 1] * v2[..., 0]) / den
        l0 = 1.0 - l1 - l2
        worst = np.minimum(np.minimum(l0, l1), l2)
        pick = np.argmax(worst, axis=1)
        rows = np.arange(len(points_bitmap))
        f = self.faces[cand[rows, pick]]
        w = np.column_stack([l0[rows, pick], l1[rows, pick], l2[rows, pick]])
        return np.asarray(np.einsum("kj,kjd->kd", w, self.folded[f]))


def _boundary_loop(faces: IntArray) -> IntArray:
    """The single outer boundary loop of a disk-like triangulation, in order."""
    half = {
        (int(a), int(b)) for f in faces.tolist() for a, b in zip(f, f[1:] + f[:1], strict=False)
    }
    nxt = {a: b for a, b in half if (b, a) not in half}
    if not nxt:
        raise BadInputError("design.fold: the crease pattern has no boundary")
    start = min(nxt)
    loop = [start]
    while True:
        v = nxt[loop[-1]]
        if v == start or len(loop) > len(nxt):
            break
        loop.append(v)
    return np.asarray(loop, dtype=np.int64)


def load_design(path: str | Path) -> DesignInput:
    """Read a design folder; :class:`BadInputError` says what is missing or corrupt."""
    folder = Path(path)
    if not folder.exists():
        raise BadInputError(f"design folder {folder} does not exist")
    if not folder.is_dir():
        raise BadInputError(f"{folder} is not a folder (expected a design folder)")
    report_path = folder / "design.json"
    fold_path = folder / "design.fold"
    if not report_path.is_file():
        raise BadInputError(f"{folder} is not a design folder: design.json is missing")
    if not fold_path.is_file():
        raise BadInputError(f"{folder}: design.fold is missing")
    try:
        report = json.loads(report_path.read_text(encoding="utf-8"))
        ratios = report["shrink_ratios"]
        rod_ratio, membrane_ratio = float(ratios["rod"]), float(ratios["membrane"])
        pitch = float(report["printer"]["pitch"])
        rod_width = float(report["parameters"]["rod_width_mm"])
        _ = report["target"]["name"]
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise BadInputError(f"{report_path}: corrupt design report ({exc!r})") from None
    try:
        fold = json.loads(fold_path.read_text(encoding="utf-8"))
        flat = np.asarray(fold["vertices_coords"], dtype=np.float64)[:, :2]
        folded = np.asarray(fold["file_frames"][0]["vertices_coords"], dtype=np.float64)
        faces = np.asarray(fold["faces_vertices"], dtype=np.int64)
        edges = np.asarray(fold["edges_vertices"], dtype=np.int64)
        material = list(fold["edges_pmt:material"])
        classes = list(fold["edges_pmt:class"])
        fraction = np.asarray(fold["edges_pmt:rodFraction"], dtype=np.float64)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, IndexError) as exc:
        raise BadInputError(f"{fold_path}: corrupt FOLD file ({exc!r})") from None
    if folded.shape != (len(flat), 3) or faces.ndim != 2 or faces.shape[1] != 3:
        raise BadInputError(f"{fold_path}: frames and faces do not match")
    if faces.min() < 0 or faces.max() >= len(flat):
        raise BadInputError(f"{fold_path}: a face index is out of range")
    bitmap = None
    png = folder / "design.png"
    if png.is_file():
        from PIL import Image

        with Image.open(png) as image:
            bitmap = np.asarray(image.convert("L")) > 127
    return DesignInput(
        folder,
        report,
        flat,
        folded,
        faces,
        edges,
        material,
        classes,
        fraction,
        bitmap,
        pitch,
        rod_ratio,
        membrane_ratio,
        rod_width,
    )
