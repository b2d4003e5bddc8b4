"""
resample.py
-----------

Resample any disk-like target mesh into the tessellation's own cell layout: a
near-equilateral triangulation of the same surface at a chosen cell size, whatever the
input's density or triangle shape.

The tessellation turns every target triangle into a surface polygon and every target
vertex into a star, so the target's triangles *are* the cells: a CAD export with
thousands of slivers or a grid of right triangles makes thousands of badly shaped stars
that no developable state holds. This module never feeds the input's triangles to the
tessellation; it only reads the surface from them.

Method (all steps vectorised; 50 k input faces take about a second):

1. **Flatten** the input with least-squares conformal maps (LSCM: per triangle the
   anti-holomorphic part of the linear map, summed in the least-squares sense, two
   boundary vertices pinned). Conformal means angle-preserving, so a near-equilateral
   triangle in the parameter plane is near-equilateral on the surface; the local scale
   is ``sqrt(area_3d / area_2d)`` per face. A flattening with folded-over triangles is
   refused (the surface is not a disk one can flatten).
2. **Outline**: the boundary loop is cut at its corners (windowed turning angle above
   :data:`CORNER_TURN_DEG`, measured over half a cell on each side so that a staircase
   of fine grid cells is not a row of corners) and each piece between corners is
   resampled at equal length (chords over quarter cells, so a staircase outline counts
   as the curve it approximates), as close to the cell size as a whole number of pieces
   allows. Corners stay where they are.
3. **Interior**: a hexagonal lattice in the parameter plane at the cell size divided by
   the mean scale, points closer than half a cell to the outline dropped; Delaunay
   triangulation of lattice and outline points, triangles outside the outline dropped,
   outline edges that Delaunay missed recovered by inserting their midpoints.
4. **Regularise**, three rounds of: edge flips that bring valences towards 6 inside and
   one triangle per 60° of outline angle (corners weigh more: a corner with a cell too
   many makes a star of slivers), then springs towards the mean edge length on the
   surface (each step mapped back through the input face's linear map).

It must never change the outline's corners or move a point off the input surface: every
output vertex is the image of a parameter point under the input's piecewise-linear map.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from pmt_lab.design.geometry import FloatArray, IntArray, boundary_loops, topology
from pmt_lab.design.targets import Target, validate
from pmt_lab.errors import BadInputError

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: The paper-size built-in target (60 mm dome, 4 rings, 96 faces) has this mean edge,
#: mm; imported targets default to it, so a 60 mm import gets about the paper's cells.
DEFAULT_CELL_SIZE_MM = 5.83
#: A boundary vertex whose outline turns by more than this (degrees, measured over half a
#: cell on each side) is a corner and is kept.
CORNER_TURN_DEG = 30.0
#: Fewest and most cells a resampled target may have.
CELL_RANGE = (6, 20000)
#: Relaxation sweeps per round (two rounds).
RELAX_SWEEPS = 15
#: Rounds of valence flips followed by relaxation.
ROUNDS = 3


@dataclass(frozen=True)
class ResampleReport:
    """What :func:`resample_mesh` did.

    Attributes
    ----------
    cell_size
        Cell (edge) size aimed at, mm.
    input_faces, faces
        Face counts before and after.
    corners
        Outline corners kept.
    min_angle_deg
        Smallest triangle angle of the result, degrees.
    edge_cv
        Coefficient of variation of the result's edge lengths.
    """

    cell_size: float
    input_faces: int
    faces: int
    corners: int
    min_angle_deg: float
    edge_cv: float


def cell_size_for(area: float, cells: int) -> float:
    """Edge length (mm) of ``cells`` equilateral triangles covering ``area`` (mm²)."""
    if not CELL_RANGE[0] <= cells <= CELL_RANGE[1]:
        raise BadInputError(f"--cells must be in {CELL_RANGE[0]}..{CELL_RANGE[1]}, got {cells}")
    return float(np.sqrt(4.0 * area / (np.sqrt(3.0) * cells)))


def surface_area(vertices: ArrayLike, faces: ArrayLike) -> float:
    """Total area of a triangle mesh, mm²."""
    tri = np.asanyarray(vertices, dtype=np.float64)[np.asanyarray(faces, dtype=np.int64)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return float(0.5 * np.linalg.norm(cross, axis=1).sum())


def lscm(vertices: FloatArray, faces: IntArray, loop: IntArray) -> FloatArray:
    """Least-squares conformal flattening of a disk.

    Parameters
    ----------
    vertices : (n, 3) float
        Surface, mm.
    faces : (m, 3) int
        Triangles, consistently wound.
    loop : (b,) int
        The boundary loop (two of its vertices, farthest apart, are pinned).

    Returns
    -------
    uv : (n, 2) float
        Parameter coordinates, orientation preserving (faces counter-clockwise), scaled
        so that the total parameter area equals the surface area.
    """
    n, m = len(vertices), len(faces)
    p = vertices[faces]  # (m, 3, 3)
    e1 = p[:, 1] - p[:, 0]
    e2 = p[:, 2] - p[:, 0]
    l1 = np.linalg.norm(e1, axis=1)
    x_axis = e1 / l1[:, None]
    normal = np.cross(e1, e2)
    area2 = np.linalg.norm(normal, axis=1)
    y_axis = np.cross(normal / area2[:, None], x_axis)
    # local complex coordinates of the three corners, counter-clockwise
    z = np.zeros((m, 3), dtype=np.complex128)
    z[:, 1] = l1
    z[:, 2] = np.einsum("ij,ij->i", e2, x_axis) + 1j * np.einsum("ij,ij->i", e2, y_axis)
    # d f / d conj(z) of the linear interpolant is (i / 4A) sum_j U_j (z_{j+2} - z_{j+1})
    coef = (np.roll(z, -2, axis=1) - np.roll(z, -1, axis=1)) / np.sqrt(0.5 * area2)[:, None]
    a, b = coef.real.reshape(-1), coef.imag.reshape(-1)
    rows = np.repeat(np.arange(m), 3)
    cols = faces.reshape(-1)
    # real rows: a u - b v ; imaginary rows: b u + a v (unknowns [u..., v...])
    mat = sp.coo_matrix(
        (
            np.concatenate([a, -b, b, a]),
            (
                np.concatenate([rows, rows, rows + m, rows + m]),
                np.concatenate([cols, cols + n, cols, cols + n]),
            ),
        ),
        shape=(2 * m, 2 * n),
    ).tocsc()
    bp = vertices[loop]
    far = np.linalg.norm(bp - bp[0], axis=1)
    i0 = int(loop[int(np.argmax(far))])
    i1 = int(loop[int(np.argmax(np.linalg.norm(vertices[loop] - vertices[i0], axis=1)))])
    pinned = np.array([i0, i1, i0 + n, i1 + n])
    span = float(np.linalg.norm(vertices[i1] - vertices[i0]))
    pinned_values = np.array([0.0, span, 0.0, 0.0])
    free = np.setdiff1d(np.arange(2 * n), pinned)
    a_free = mat[:, free]
    rhs = -(mat[:, pinned] @ pinned_values)
    from scipy.sparse.linalg import spsolve

    normal_matrix = (a_free.T @ a_free).tocsc()
    solution = spsolve(normal_matrix, a_free.T @ rhs)
    x = np.zeros(2 * n)
    x[free] = solution
    x[pinned] = pinned_values
    uv = np.column_stack([x[:n], x[n:]])
    # one global similarity: centre and match the areas
    area_uv = _signed_areas(uv, faces)
    total = float(area_uv.sum())
    if total < 0:  # cannot happen for a consistent winding, kept as a guard
        uv[:, 1] *= -1.0
        total = -total
    scale = np.sqrt(0.5 * float(area2.sum()) / total) if total > 0 else 1.0
    return np.asarray((uv - uv.mean(axis=0)) * scale)


def _signed_areas(uv: FloatArray, faces: IntArray) -> FloatArray:
    t = uv[faces]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    return np.asarray(0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]))


class SurfaceMap:
    """The input's piecewise-linear map from the parameter plane to the surface.

    Parameters
    ----------
    uv : (n, 2) float
        Parameter coordinates of the input vertices.
    vertices : (n, 3) float
        Their surface positions, mm.
    faces : (m, 3) int
        Input triangles.
    """

    def __init__(self, uv: FloatArray, vertices: FloatArray, faces: IntArray) -> None:
        from scipy.spatial import cKDTree

        self.uv, self.vertices, self.faces = uv, vertices, faces
        tri = uv[faces]
        self.origin = tri[:, 0]
        basis = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]], axis=2)  # (m, 2, 2)
        self.inverse = np.linalg.inv(basis)
        p = vertices[faces]
        edges3 = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], axis=2)  # (m, 3, 2)
        self.jacobian = edges3 @ self.inverse  # (m, 3, 2): d(surface) / d(uv)
        jt = np.transpose(self.jacobian, (0, 2, 1))
        self.pseudo_inverse = np.linalg.solve(jt @ self.jacobian, jt)  # (m, 2, 3)
        self.tree = cKDTree(tri.mean(axis=1))
        self.k = min(16, len(faces))

    def locate(self, points: FloatArray) -> tuple[IntArray, FloatArray, FloatArray]:
        """Face, barycentric coordinates and the worst coordinate of each point.

        Returns
        -------
        face : (p,) int
        bary : (p, 3) float
        worst : (p,) float
            Smallest barycentric coordinate (negative: the point is outside that face,
            i.e. outside the surface when it is the best face).
        """
        _, cand = self.tree.query(points, k=self.k)
        cand = np.asarray(cand, dtype=np.int64).reshape(len(points), -1)
        local = np.einsum(
            "pkij,pkj->pki", self.inverse[cand], points[:, None, :] - self.origin[cand]
        )
        bary = np.concatenate([1.0 - local.sum(axis=2, keepdims=True), local], axis=2)
        worst = bary.min(axis=2)
        best = np.argmax(worst, axis=1)
        idx = np.arange(len(points))
        face, chosen, low = cand[idx, best], bary[idx, best], worst[idx, best]
        missing = np.flatnonzero(low < -1e-9)
        for i in missing.tolist():  # rare: a long sliver's centroid is far away
            loc = np.einsum("mij,mj->mi", self.inverse, points[i] - self.origin)
            all_bary = np.column_stack([1.0 - loc.sum(axis=1), loc])
            j = int(np.argmax(all_bary.min(axis=1)))
            face[i], chosen[i], low[i] = j, all_bary[j], all_bary[j].min()
        return face, chosen, low

    def to_surface(self, points: FloatArray) -> FloatArray:
        """(p, 3) float: surface positions of parameter points (mm)."""
        face, bary, _ = self.locate(points)
        clipped = np.clip(bary, 0.0, None)
        clipped /= clipped.sum(axis=1, keepdims=True)
        return np.asarray(np.einsum("pk,pkd->pd", clipped, self.vertices[self.faces[face]]))


def _arc(points: FloatArray) -> FloatArray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def _interp(arc: FloatArray, values: FloatArray, at: FloatArray) -> FloatArray:
    return np.column_stack([np.interp(at, arc, values[:, d]) for d in range(values.shape[1])])


def outline(uv_loop: FloatArray, xyz_loop: FloatArray, cell: float) -> tuple[FloatArray, IntArray]:
    """Resample the boundary loop at about ``cell`` (3D arc length), corners kept.

    Parameters
    ----------
    uv_loop : (b, 2) float
        Boundary loop in the parameter plane, counter-clockwise.
    xyz_loop : (b, 3) float
        The same loop on the surface, mm.
    cell
        Aimed spacing, mm.

    Returns
    -------
    samples : (k, 2) float
        New outline points in the parameter plane, counter-clockwise.
    corners : (c,) int
        Indices into ``samples`` of the corners kept.
    """
    closed3 = np.vstack([xyz_loop, xyz_loop[:1]])
    closed2 = np.vstack([uv_loop, uv_loop[:1]])
    arc = _arc(closed3)
    total = float(arc[-1])
    s = arc[:-1]
    half = 0.5 * cell

    def at(positions: FloatArray) -> FloatArray:
        return _interp(arc, closed2, np.mod(positions, total))

    # turning angle over half a cell each side, in the (angle-preserving) plane
    before = at(s) - at(s - half)
    after = at(s + half) - at(s)
    turn = np.arctan2(
        before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0],
        np.einsum("ij,ij->i", before, after),
    )
    strength = np.abs(turn)
    candidates = np.flatnonzero(strength > np.radians(CORNER_TURN_DEG))
    corners: list[int] = []
    for i in candidates[np.argsort(-strength[candidates])].tolist():
        gap = np.abs(s[corners] - s[i])
        if np.all(np.minimum(gap, total - gap) > half):
            corners.append(i)
    corners.sort()

    def pieces(start: float, stop: float, minimum: int) -> FloatArray:
        # equal spacing in chord length over quarter cells, not in polyline arc length:
        # a staircase of fine grid cells is as long as the curve it approximates
        steps = max(4, int(np.ceil(4.0 * (stop - start) / cell)))
        dense = np.linspace(start, stop, steps + 1)
        xyz_dense = _interp(arc, closed3, np.mod(dense, total))
        sigma = _arc(xyz_dense)
        count = max(minimum, round(float(sigma[-1]) / cell))
        even = np.linspace(0.0, float(sigma[-1]), count, endpoint=False)
        return at(np.interp(even, sigma, dense))

    if not corners:
        return pieces(0.0, total, 3), np.zeros(0, dtype=np.int64)
    samples: list[FloatArray] = []
    corner_ids: list[int] = []
    for k, c in enumerate(corners):
        start = s[c]
        stop = s[corners[(k + 1) % len(corners)]]
        if stop <= start:
            stop += total
        corner_ids.append(sum(len(x) for x in samples))
        samples.append(pieces(start, stop, 1))
    return np.concatenate(samples), np.asarray(corner_ids, dtype=np.int64)


def _hex_lattice(lo: FloatArray, hi: FloatArray, spacing: float) -> FloatArray:
    rows = np.arange(lo[1] - spacing, hi[1] + spacing, spacing * np.sqrt(3.0) / 2.0)
    pts = []
    for j, y in enumerate(rows):
        x = np.arange(lo[0] - spacing, hi[0] + spacing, spacing) + (0.5 * spacing if j % 2 else 0)
        pts.append(np.column_stack([x, np.full(len(x), y)]))
    return np.concatenate(pts)


def _triangulate(points: FloatArray, polygon: object) -> IntArray:
    """Delaunay triangles of ``points`` inside the outline polygon, counter-clockwise."""
    import shapely
    from scipy.spatial import Delaunay

    tri = np.asarray(Delaunay(points).simplices, dtype=np.int64)
    centroid = points[tri].mean(axis=1)
    inside = np.asarray(shapely.contains_xy(polygon, centroid[:, 0], centroid[:, 1]), bool)
    kept: IntArray = tri[inside]
    area = _signed_areas(points, kept)
    kept[area < 0] = kept[area < 0][:, [0, 2, 1]]
    return kept


def _missing_outline_edges(faces: IntArray, n_outline: int) -> IntArray:
    """Indices i whose outline edge (i, i + 1) is not a triangle edge."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = set((np.minimum(edges[:, 0], edges[:, 1]) * 10**9 + np.maximum(*edges.T)).tolist())
    i = np.arange(n_outline)
    j = (i + 1) % n_outline
    want = np.minimum(i, j) * 10**9 + np.maximum(i, j)
    return np.asarray([k for k, w in zip(i.tolist(), want.tolist(), strict=True) if w not in key])


def _target_valence(ring: FloatArray) -> IntArray:
    """Ideal valence of each outline point: one 60° triangle per 60° of interior angle."""
    before = ring - np.roll(ring, 1, axis=0)
    after = np.roll(ring, -1, axis=0) - ring
    turn = np.arctan2(
        before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0],
        np.einsum("ij,ij->i", before, after),
    )
    interior = np.pi - turn
    return np.asarray(np.maximum(2, np.round(interior / (np.pi / 3.0)) + 1), dtype=np.int64)


def _min_angle(p: FloatArray) -> float:
    """Smallest angle (rad) of a triangle given as (3, 2) points."""
    worst = np.pi
    for k in range(3):
        u, v = p[(k + 1) % 3] - p[k], p[(k + 2) % 3] - p[k]
        cos = float(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)))
        worst = min(worst, float(np.arccos(np.clip(cos, -1.0, 1.0))))
    return worst


def _flip_for_valence(points: FloatArray, faces: IntArray, n_fixed: int) -> IntArray:
    """Flip interior edges while that brings valences closer to 6 (outline: by angle).

    Edges stay where the flipped pair would be non-convex or have an angle under 20°
    in the (conformal) plane.
    """
    goal = np.full(len(points), 6, dtype=np.int64)
    goal[:n_fixed] = _target_valence(points[:n_fixed])
    # a corner with one cell too many makes a star of slivers: it counts more
    weight = np.ones(len(points))
    weight[:n_fixed][goal[:n_fixed] != 4] = 5.0
    tris = [tuple(int(v) for v in f) for f in faces]
    limit = np.radians(20.0)
    for _ in range(20):
        edges = np.concatenate(
            [np.asarray(tris)[:, [0, 1]], np.asarray(tris)[:, [1, 2]], np.asarray(tris)[:, [2, 0]]]
        )
        valence = np.bincount(
            np.unique(np.sort(edges, axis=1), axis=0).reshape(-1), minlength=len(points)
        )
        owner: dict[tuple[int, int], int] = {}
        for i, (a, b, c) in enumerate(tris):
            owner[(a, b)], owner[(b, c)], owner[(c, a)] = i, i, i
        dirty: set[int] = set()
        flips = 0
        for (a, b), i in list(owner.items()):
            j = owner.get((b, a))
            if j is None or a > b or i in dirty or j in dirty:
                continue
            c = next(v for v in tris[i] if v not in (a, b))
            d = next(v for v in tris[j] if v not in (a, b))
            before = sum(weight[v] * (valence[v] - goal[v]) ** 2 for v in (a, b, c, d))
            valence[[a, b]] -= 1
            valence[[c, d]] += 1
            after = sum(weight[v] * (valence[v] - goal[v]) ** 2 for v in (a, b, c, d))
            new1, new2 = (a, d, c), (d, b, c)
            ok = after < before and all(
                _signed_areas(points, np.asarray([t]))[0] > 0
                and _min_angle(points[list(t)]) > limit
                for t in (new1, new2)
            )
            if not ok:
                valence[[a, b]] += 1
                valence[[c, d]] -= 1
                continue
            tris[i], tris[j] = new1, new2
            dirty |= {i, j}
            flips += 1
        if not flips:
            break
    return np.asarray(tris, dtype=np.int64)


def _relax(
    points: FloatArray,
    faces: IntArray,
    n_fixed: int,
    surface: SurfaceMap,
    sweeps: int,
    limit: float,
) -> FloatArray:
    """Spring the free points towards equal edge lengths, staying on the surface."""
    n = len(points)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    free = np.arange(n_fixed, n)
    pts = points.copy()
    for _ in range(sweeps):
        face, _, _ = surface.locate(pts[free])
        xyz = surface.to_surface(pts)
        # springs towards the mean edge length: equal sizes, not only equal shapes
        d = xyz[edges[:, 1]] - xyz[edges[:, 0]]
        length = np.linalg.norm(d, axis=1)
        pull = ((length - length.mean()) / np.maximum(length, 1e-300))[:, None] * d
        force = np.zeros_like(xyz)
        np.add.at(force, edges[:, 0], pull)
        np.add.at(force, edges[:, 1], -pull)
        goal = xyz[free] + 0.3 * force[free]
        step = np.einsum("pij,pj->pi", surface.pseudo_inverse[face], goal - xyz[free])
        size = np.linalg.norm(step, axis=1)
        step *= np.minimum(1.0, limit / np.maximum(size, 1e-300))[:, None]
        moved = pts[free] + step
        _, _, worst = surface.locate(moved)
        keep = worst >= -1e-9  # a step that leaves the surface is not taken
        pts[free[keep]] = moved[keep]
    return pts


def resample_mesh(
    vertices: ArrayLike,
    faces: ArrayLike,
    cell_size: float,
    progress: Progress | None = None,
) -> tuple[FloatArray, IntArray, ResampleReport]:
    """A near-equilateral triangulation of a disk-like surface at ``cell_size``.

    Parameters
    ----------
    vertices : (n, 3) float
        Input surface, mm (validated disk).
    faces : (m, 3) int
        Input triangles, consistently wound (normals to the front side).
    cell_size
        Aimed edge length, mm (> 0).
    progress
        Called with one-line progress messages.

    Returns
    -------
    vertices : (k, 3) float
        Points on the input surface, mm; the outline's corners are input vertices.
    faces : (j, 3) int
        Near-equilateral triangles, wound like the input.
    report
        Counts and quality.
    """
    say = progress or (lambda message: None)
    xyz = np.asanyarray(vertices, dtype=np.float64)
    tris = np.asanyarray(faces, dtype=np.int64)
    if not cell_size > 0:
        raise BadInputError(f"cell size must be > 0 mm, got {cell_size}")
    area = surface_area(xyz, tris)
    expected = area / (np.sqrt(3.0) / 4.0 * cell_size**2)
    if not CELL_RANGE[0] <= expected <= CELL_RANGE[1]:
        raise BadInputError(
            f"cell size {cell_size:.3g} mm gives about {expected:.0f} cells on this "
            f"{area:.0f} mm² target; choose a cell size for {CELL_RANGE[0]}..{CELL_RANGE[1]} "
            "cells (--cell-size MM or --cells N)"
        )
    topo = topology(tris, len(xyz))
    loop = boundary_loops(topo)[0]
    say(f"flattening {len(tris)} input faces (conformal map)")
    uv = lscm(xyz, tris, loop)
    flipped = int(np.sum(_signed_areas(uv, tris) <= 0))
    if flipped:
        raise BadInputError(
            f"the target cannot be flattened without folding {flipped} of its triangles over "
            "(is it a disk-like patch, not a tube or a fold?); give a simpler patch or use "
            "--keep-mesh to design on its own triangles"
        )
    surface = SurfaceMap(uv, xyz, tris)
    scale = float(np.sqrt(area / _signed_areas(uv, tris).sum()))  # ~1 after lscm's scaling
    say(f"resampling the outline at {cell_size:.2f} mm (corners kept)")
    ring, corner_ids = outline(uv[loop], xyz[loop], cell_size)
    import shapely

    polygon = shapely.Polygon(ring)
    if not polygon.is_valid:
        raise BadInputError(
            "the target's outline crosses itself when flattened; give a simpler patch or use "
            "--keep-mesh"
        )
    spacing = cell_size / scale
    lattice = _hex_lattice(ring.min(axis=0), ring.max(axis=0), spacing)
    inside = shapely.contains_xy(polygon, lattice[:, 0], lattice[:, 1])
    lattice = lattice[inside]
    far = shapely.distance(shapely.points(lattice), polygon.exterior) > 0.5 * spacing
    lattice = lattice[far]
    say(f"triangulating {len(ring)} outline and {len(lattice)} interior points")
    points = np.vstack([ring, lattice])
    n_fixed = len(ring)
    out = _triangulate(points, polygon)
    for _ in range(8):  # recover outline edges Delaunay missed
        missing = _missing_outline_edges(out, n_fixed)
        if not len(missing):
            break
        closed = np.vstack([ring, ring[:1]])
        mids = 0.5 * (closed[missing] + closed[missing + 1])
        order = np.argsort(np.concatenate([np.arange(n_fixed), missing + 0.5]), kind="stable")
        ring = np.vstack([ring, mids])[order]
        remap = np.argsort(order)
        corner_ids = remap[corner_ids]
        n_fixed = len(ring)
        polygon = shapely.Polygon(ring)
        points = np.vstack([ring, lattice])
        out = _triangulate(points, polygon)
    else:
        raise BadInputError(
            "could not triangulate the target's outline at this cell size; try a larger --cell-size"
        )
    say("relaxing towards equilateral cells on the surface")
    for _ in range(ROUNDS):
        out = _flip_for_valence(points, out, n_fixed)
        points = _relax(points, out, n_fixed, surface, RELAX_SWEEPS, 0.25 * spacing)
    used = np.unique(out)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    points, out = points[used], remap[out]
    new_xyz = surface.to_surface(points)
    report = _quality(new_xyz, out, cell_size, len(tris), len(corner_ids))
    say(
        f"resampled {len(tris)} faces into {len(out)} cells of {cell_size:.2f} mm "
        f"({len(corner_ids)} corners kept, least angle {report.min_angle_deg:.0f}°, edge "
        f"spread {100 * report.edge_cv:.0f} %)"
    )
    return new_xyz, out, report


def _quality(
    xyz: FloatArray, faces: IntArray, cell: float, input_faces: int, corners: int
) -> ResampleReport:
    from pmt_lab.design.geometry import corner_angles

    angles, _ = corner_angles(xyz, faces)
    edges = np.unique(
        np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1),
        axis=0,
    )
    lengths = np.linalg.norm(xyz[edges[:, 0]] - xyz[edges[:, 1]], axis=1)
    return ResampleReport(
        cell_size=cell,
        input_faces=input_faces,
        faces=len(faces),
        corners=corners,
        min_angle_deg=float(np.degrees(angles.min())),
        edge_cv=float(lengths.std() / lengths.mean()),
    )


def resample_target(
    target: Target,
    cell_size: float | None = None,
    cells: int | None = None,
    progress: Progress | None = None,
) -> Target:
    """The target resampled into near-equilateral cells (see :func:`resample_mesh`).

    Parameters
    ----------
    target
        A validated target, mm.
    cell_size
        Aimed cell (edge) size, mm; default :data:`DEFAULT_CELL_SIZE_MM` (the paper's
        cell for a 60 mm target) unless ``cells`` is given.
    cells
        Aimed number of cells (triangles) instead of a size.
    progress
        Called with one-line progress messages.

    Returns
    -------
    target
        Same name, validated; ``parameters`` record the cell size, the input's face count
        and the corners kept.
    """
    if cell_size is not None and cells is not None:
        raise BadInputError("give --cells or --cell-size, not both")
    if cells is not None:
        cell_size = cell_size_for(surface_area(target.vertices, target.faces), cells)
    elif cell_size is None:
        cell_size = DEFAULT_CELL_SIZE_MM
    vertices, faces, report = resample_mesh(target.vertices, target.faces, cell_size, progress)
    validate(vertices, faces, f"{target.name} (resampled at {cell_size:.2f} mm)")
    params = dict(target.parameters)
    params.update(
        {
            "cell_size": round(float(cell_size), 6),
            "input_faces": report.input_faces,
            "corners_kept": report.corners,
        }
    )
    return Target(target.name, vertices, faces, params)
