"""Our FOLD file read the way Origami Simulator's importer and solver read it.

Checked against amandaghassaei/OrigamiSimulator (``js/importer.js``, ``js/pattern.js``
``processFold`` / ``getFacesAndVerticesForEdges``, ``js/model.js``, the ``thetaCalc``
shader in ``index.html``): the importer insists on ``vertices_coords``,
``edges_vertices``, ``edges_assignment`` and ``faces_vertices``; with ``edges_foldAngle``
present it takes those (degrees) as the creases' target angles without asking; it reads
only the key frame (``file_frames`` are ignored: it folds from the flat pattern), maps a
2D vertex ``(x, y)`` to ``(x, 0, y)``, builds a crease for every ``M``, ``V`` and ``F``
edge from the first two faces holding both its vertices — face 1 the one where the edge
runs ``v1 -> v2`` — and measures a crease as ``atan2((n1 x e) . n2, n1 . n2)`` with ``n``
the faces' winding normals and ``e`` along ``v1 -> v2``. So the property that matters is
that this angle, measured on our folded frame, is our ``edges_foldAngle``: then folding
the flat key frame in the simulator lands on our folded frame (and not its mirror).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pmt_lab.design.exports import fold_dict
from tests.design.helpers import small_design


def _simulator_crease_angles(fold: dict) -> dict[int, float]:
    """Target-angle check the simulator's way: edge index -> its measure of our folded
    frame, degrees (edges it builds a crease for)."""
    coords = np.asarray(fold["file_frames"][0]["vertices_coords"], dtype=np.float64)
    faces = fold["faces_vertices"]
    out: dict[int, float] = {}
    for i, (v1, v2) in enumerate(fold["edges_vertices"]):
        if fold["edges_assignment"][i] not in ("M", "V", "F"):
            continue
        found = [f for f in faces if v1 in f and v2 in f][:2]
        assert len(found) == 2, f"edge {i}: the simulator finds {len(found)} faces"
        face1 = next(f for f in found if f[(f.index(v1) + 1) % 3] == v2)  # runs v1 -> v2
        face2 = next(f for f in found if f is not face1)

        def normal(f: list[int]) -> np.ndarray:
            a, b, c = coords[f]
            n = np.cross(b - a, c - a)
            return np.asarray(n / np.linalg.norm(n), dtype=np.float64)

        n1, n2 = normal(face1), normal(face2)
        e = coords[v2] - coords[v1]
        e /= np.linalg.norm(e)
        out[i] = math.degrees(math.atan2(float(np.cross(n1, e) @ n2), float(n1 @ n2)))
    return out


@pytest.mark.parametrize(
    ("name", "perimeter", "rings"),
    [("gyroid", "partial", 2), ("dome", "full", 1), ("saddle", "none", 2)],
)
def test_the_simulator_folds_our_pattern_into_our_folded_frame(
    name: str, perimeter: str, rings: int
) -> None:
    fold = fold_dict(small_design(name, perimeter, rings=rings))
    assert {"vertices_coords", "edges_vertices", "edges_assignment", "faces_vertices"} <= set(fold)
    angles = fold["edges_foldAngle"]
    assert len(angles) == len(fold["edges_vertices"])
    # a null or non-finite target on a crease would reach the GPU solver as NaN
    assert all(a is not None and math.isfinite(a) and -180 <= a <= 180 for a in angles)
    assert all(len(c) == 2 for c in fold["vertices_coords"])  # a flat key frame
    assert "creasePattern" in fold["frame_classes"]  # the simulator draws the pattern
    measured = _simulator_crease_angles(fold)
    assert measured  # creases were built
    for i, theta in measured.items():
        assert theta == pytest.approx(angles[i], abs=1e-6), (
            f"edge {i} ({fold['edges_assignment'][i]})"
        )
    if perimeter == "full":
        assert "F" in fold["edges_assignment"]  # flat boundary tucks: facets to the simulator


def test_a_mirrored_winding_would_fold_the_other_way() -> None:
    """The check can fail: reversed faces flip every crease the simulator measures."""
    fold = fold_dict(small_design("gyroid", "partial", rings=2))
    fold["faces_vertices"] = [f[::-1] for f in fold["faces_vertices"]]
    measured = _simulator_crease_angles(fold)
    wrong = [i for i, t in measured.items() if abs(t - fold["edges_foldAngle"][i]) > 1.0]
    assert len(wrong) > 0.9 * len(measured)
