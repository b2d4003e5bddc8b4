"""
unfold.py
---------

Unfold a developable 3D state into its flat crease pattern.

Breadth-first over the face-adjacency graph: the first face is laid down from its edge
lengths; each next face is reached across an edge whose two ends are already placed and
gets its third vertex from its two 3D edge lengths, on the left of the shared edge (faces
stay counter-clockwise). A vertex reached again by another path is compared with its first
placement: after a converged solve the disagreement is round-off. Checks on every unfold:
placement consistency, no flipped (clockwise) flat triangle, and no global overlap (the
flat triangles' union has the area of their sum).
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pmt_lab.design.geometry import FloatArray, IntArray, Topology, edge_lengths
from pmt_lab.design.tolerances import tol
from pmt_lab.errors import WorkFailedError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FlatPattern:
    """The flat crease pattern.

    Attributes
    ----------
    vertices : (n, 2) float
        Flat positions, mm, in the design frame (isometric to the solved 3D state),
        centred on the bounding box and rotated so its principal axes are x and y.
    disagreement
        Max placement disagreement over the mean edge length (relative).
    length_error
        Max relative difference between flat and 3D edge lengths.
    min_signed_area
        Smallest flat triangle signed area over the mean edge length squared (> 0).
    overlap
        Relative area excess of the triangles over their union (0 when none overlap).
    """

    vertices: FloatArray
    disagreement: float
    length_error: float
    min_signed_area: float
    overlap: float

    @property
    def size(self) -> tuple[float, float]:
        """Bounding-box width and height, mm."""
        extent = np.ptp(self.vertices, axis=0)
        return float(extent[0]), float(extent[1])


def _place_third(pa: FloatArray, pb: FloatArray, la: float, lb: float) -> FloatArray:
    """Point at distance ``la`` from ``pa`` and ``lb`` from ``pb``, left of ``pa -> pb``."""
    d = pb - pa
    base = float(np.hypot(d[0], d[1]))
    along = (la * la - lb * lb + base * base) / (2.0 * base)
    height = np.sqrt(max(la * la - along * along, 0.0))
    ex = d / base
    ey = np.array([-ex[1], ex[0]])
    return np.asarray(pa + along * ex + height * ey)


def unfold(vertices: ArrayLike, topo: Topology, check: bool = True) -> FlatPattern:
    """Unfold a developable triangle mesh (a disk) into the plane.

    Parameters
    ----------
    vertices : (n, 3) float
        Developable 3D state, mm.
    topo
        Its topology (faces counter-clockwise).
    check
        Raise :class:`WorkFailedError` when a check fails (else just report).

    Returns
    -------
    pattern
        Flat vertices and check results.
    """
    vertices = np.asanyarray(vertices, dtype=np.float64)
    faces = topo.faces
    n, m = len(vertices), len(faces)
    flat = np.zeros((n, 2))
    placed = np.zeros(n, dtype=bool)
    disagreement = 0.0
    # face adjacency through interior edges
    neighbours: list[list[int]] = [[] for _ in range(m)]
    for f0, f1 in topo.edges_faces[topo.interior_edge].tolist():
        neighbours[f0].append(f1)
        neighbours[f1].append(f0)
    a, b, c = faces[0]
    lab = float(np.linalg.norm(vertices[b] - vertices[a]))
    flat[a] = 0.0
    flat[b] = (lab, 0.0)
    flat[c] = _place_third(
        flat[a],
        flat[b],
        float(np.linalg.norm(vertices[c] - vertices[a])),
        float(np.linalg.norm(vertices[c] - vertices[b])),
    )
    placed[[a, b, c]] = True
    seen = np.zeros(m, dtype=bool)
    seen[0] = True
    queue = deque([0])
    while queue:
        f = queue.popleft()
        for g in neighbours[f]:
            if seen[g]:
                continue
            seen[g] = True
            tri = faces[g]
            known = placed[tri]
            # rotate the face so its first two corners are placed: they are the shared edge
            k = next(i for i in range(3) if known[i] and known[(i + 1) % 3])
            p, q, r = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
            guess = _place_third(
                flat[p],
                flat[q],
                float(np.linalg.norm(vertices[r] - vertices[p])),
                float(np.linalg.norm(vertices[r] - vertices[q])),
            )
            if placed[r]:
                disagreement = max(disagreement, float(np.linalg.norm(guess - flat[r])))
            else:
                flat[r] = guess
                placed[r] = True
            queue.append(g)
    if not seen.all():
        raise WorkFailedError("unfold: the mesh is not connected")
    # centre and rotate onto the principal axes (largest extent along x)
    centred = flat - flat.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    rotated = centred @ vt.T
    if np.linalg.det(vt) < 0:
        rotated[:, 1] *= -1.0  # keep the orientation (faces counter-clockwise)
    lo, hi = rotated.min(axis=0), rotated.max(axis=0)
    rotated -= 0.5 * (lo + hi)
    scale = float(np.mean(edge_lengths(vertices, topo.edges)))
    flat3 = np.column_stack([rotated, np.zeros(n)])
    len_flat = edge_lengths(flat3, topo.edges)
    len_3d = edge_lengths(vertices, topo.edges)
    length_error = float(np.max(np.abs(len_flat - len_3d) / len_3d))
    tri = rotated[faces]
    signed = 0.5 * (
        (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
        - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0])
    )
    overlap = global_overlap(rotated, faces)
    pattern = FlatPattern(
        vertices=rotated,
        disagreement=disagreement / scale,
        length_error=length_error,
        min_signed_area=float(signed.min() / scale**2),
        overlap=overlap,
    )
    logger.info(
        "unfold: disagreement %.2e, length error %.2e, min area %.3e, overlap %.2e",
        pattern.disagreement,
        pattern.length_error,
        pattern.min_signed_area,
        pattern.overlap,
    )
    if check:
        check_pattern(pattern)
    return pattern


def check_pattern(pattern: FlatPattern) -> None:
    """Raise :class:`WorkFailedError` when an unfold check fails."""
    if pattern.disagreement > tol.unfold or pattern.length_error > tol.unfold:
        raise WorkFailedError(
            f"unfold: placements disagree by {pattern.disagreement:.2e} (relative, edge lengths "
            f"{pattern.length_error:.2e}); the 3D state is not developable"
        )
    if pattern.min_signed_area <= tol.degenerate_area:
        raise WorkFailedError(
            f"unfold: a flat triangle is flipped or degenerate (signed area "
            f"{pattern.min_signed_area:.2e} of the mean edge squared)"
        )
    if pattern.overlap > tol.overlap:
        raise WorkFailedError(
            f"unfold: the flat pattern overlaps itself ({pattern.overlap:.2e} of its area)"
        )


def global_overlap(flat: ArrayLike, faces: IntArray) -> float:
    """Relative excess of the triangles' summed area over the area of their union.

    Parameters
    ----------
    flat : (n, 2) float
    faces : (m, 3) int

    Returns
    -------
    excess
        ``(sum(areas) - area(union)) / sum(areas)``; 0 for a pattern without overlap.
    """
    import shapely

    flat = np.asanyarray(flat, dtype=np.float64)
    tri = flat[faces]
    polygons = shapely.polygons(np.concatenate([tri, tri[:, :1]], axis=1))
    total = float(np.sum(shapely.area(polygons)))
    union = float(shapely.area(shapely.union_all(polygons, grid_size=None)))
    return max(0.0, (total - union) / total)
