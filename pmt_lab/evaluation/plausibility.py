"""Is this a scan of a film of this target? Checks before a score is reported or stored.

The registration always finds *some* pose, and a score then follows: one triangle scored
1.8 % against the dome (better than a real film), a tetrahedron and a dome scan were
scored against the saddle, and all were stored with their sample. A film's scan has many
points, an area like the target's, and — after registration — lies over most of the
target. These checks say which of those fails, with the numbers:

* **points**: at least :data:`MIN_SCAN_VERTICES` vertices;
* **area**: scan area / target area within ``[1/MAX_AREA_RATIO, MAX_AREA_RATIO]``;
* **coverage**: the fraction of the target's area (face centroids weighted by area)
  whose closest point on the registered scan lies within :data:`COVERAGE_DISTANCE_FRACTION`
  of the target's diagonal; at least :data:`MIN_COVERAGE`. It is reported as
  ``coverage`` in the ``evaluate`` JSON.

Never imports a face or the database: the CLI decides what to store.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pmt_lab.errors import BadInputError

#: Fewest vertices a scan of a film can have (a structured-light scan has 10⁴–10⁶).
MIN_SCAN_VERTICES = 50
#: Largest ratio between the scan's and the target's surface areas, either way.
MAX_AREA_RATIO = 3.0
#: A target point counts as covered within this fraction of the target's diagonal of a
#: scan vertex (5 %: the paper's worst films deviate by about 3 % on average).
COVERAGE_DISTANCE_FRACTION = 0.05
#: Least covered fraction of the target's area.
MIN_COVERAGE = 0.5


def surface_area(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> float:
    """Total area of a triangle mesh, mm²."""
    p = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def check_points(scan_vertices: NDArray[np.float64], source: str) -> None:
    """Refuse a scan with too few vertices to be a film's."""
    if len(scan_vertices) < MIN_SCAN_VERTICES:
        raise BadInputError(
            f"scan {source}: {len(scan_vertices)} vertices; a scan of a film has at least "
            f"{MIN_SCAN_VERTICES} (is this a scan?)"
        )


def check_area(
    scan_vertices: NDArray[np.float64],
    scan_faces: NDArray[np.int64],
    target_vertices: NDArray[np.float64],
    target_faces: NDArray[np.int64],
    source: str,
) -> float:
    """Refuse a scan whose area is far from the target's; return the ratio."""
    target = surface_area(target_vertices, target_faces)
    ratio = surface_area(scan_vertices, scan_faces) / target if target > 0 else np.inf
    if not 1.0 / MAX_AREA_RATIO <= ratio <= MAX_AREA_RATIO:
        raise BadInputError(
            f"scan {source}: its area is {ratio:.3g} × the target's (allowed "
            f"{1.0 / MAX_AREA_RATIO:.2g}–{MAX_AREA_RATIO:g} ×); is this a scan of this film?"
        )
    return float(ratio)


def coverage(
    moved_scan: NDArray[np.float64],
    scan_faces: NDArray[np.int64],
    target_vertices: NDArray[np.float64],
    target_faces: NDArray[np.int64],
    diagonal: float,
) -> float:
    """Fraction of the target's area within reach of the registered scan's surface (0–1):
    target face centroids, each weighted by its face's area, measured to the
    closest point of the scan's triangles (so a coarse scan is not penalised for its
    vertex spacing)."""
    from pmt_lab.evaluation.closest import TriangleIndex

    p = np.asarray(target_vertices, dtype=np.float64)[np.asarray(target_faces, dtype=np.int64)]
    centroids = p.mean(axis=1)
    areas = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    index = TriangleIndex(
        np.asarray(moved_scan, dtype=np.float64), np.asarray(scan_faces, dtype=np.int64)
    )
    distance = index.query(centroids).distance
    covered = distance <= COVERAGE_DISTANCE_FRACTION * diagonal
    total = float(areas.sum())
    return float(areas[covered].sum() / total) if total > 0 else 0.0


def check_coverage(value: float, source: str) -> None:
    """Refuse a registered scan that lies over too little of the target."""
    if value < MIN_COVERAGE:
        raise BadInputError(
            f"scan {source} covers {100 * value:.0f} % of the target after registration "
            f"(at least {100 * MIN_COVERAGE:.0f} % within "
            f"{100 * COVERAGE_DISTANCE_FRACTION:g} % of its diagonal); is this a scan of "
            "this film?"
        )


#: Normalised Gauss sign (:func:`curvature_sign`) beyond which a surface counts as clearly
#: dome-like (> +) or clearly saddle-like (< −).
CLEAR_CURVATURE = 0.2


def curvature_sign(
    points: NDArray[np.float64], centre: NDArray[np.float64], axes: NDArray[np.float64]
) -> float:
    """``(4ac − b²) / (|a| + |c|)²`` of the quadric ``z = ax² + bxy + cy² + dx + ey + f``
    fitted to ``points`` in the frame (``centre``, ``axes`` rows: x, y, normal): about +1
    for a dome, −1 for a saddle of equal principal curvatures, near 0 for a cylinder or a
    flat patch (a number in [−∞, 1])."""
    q = (np.asarray(points, dtype=np.float64) - centre) @ axes.T
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    design = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    (a, b, c, *_), *_ = np.linalg.lstsq(design, z, rcond=None)
    scale = (abs(a) + abs(c)) ** 2
    return float((4 * a * c - b * b) / scale) if scale > 0 else 0.0


def check_curvature(
    moved_scan: NDArray[np.float64], target_vertices: NDArray[np.float64], source: str
) -> None:
    """Refuse a registered scan that curves the other way from its target (a dome scan
    against a saddle: its deviation alone, ~4 %, looks like a poor film's)."""
    t = np.asarray(target_vertices, dtype=np.float64)
    centre = t.mean(axis=0)
    axes = np.linalg.svd(t - centre, full_matrices=False)[2]  # rows: x, y, normal
    target_sign = curvature_sign(t, centre, axes)
    scan_sign = curvature_sign(moved_scan, centre, axes)
    if abs(target_sign) > CLEAR_CURVATURE and abs(scan_sign) > CLEAR_CURVATURE:
        if np.sign(target_sign) != np.sign(scan_sign):
            shapes = {True: "dome-like (positive Gaussian curvature)", False: "saddle-like"}
            raise BadInputError(
                f"scan {source} is {shapes[scan_sign > 0]} and the target "
                f"{shapes[target_sign > 0]}; is this a scan of this film?"
            )


__all__ = [
    "MAX_AREA_RATIO",
    "MIN_COVERAGE",
    "MIN_SCAN_VERTICES",
    "check_area",
    "check_coverage",
    "check_curvature",
    "check_points",
    "coverage",
    "curvature_sign",
    "surface_area",
]
