"""
mesh.py
-------

The flat film as a triangle mesh that conforms to the rod/membrane boundaries.

Input is two planar regions in the swollen (LCD) frame, mm: the *film* (everything that
is there) and the *rods* (what the LCD exposed). Their boundaries are resampled at the
requested edge lengths and become constraint segments; the film's interior gets a
hexagonal lattice of points (near-equilateral triangles, which the hinge bending energy
needs to match plate theory); a Delaunay triangulation is split along missing segments
until every constraint segment is a mesh edge (conforming Delaunay). Every triangle then
lies wholly inside one material: there are no mixed triangles, which would fake rod
strain. The two sides of a rod strip are sampled face to face, so a strip one triangle
across bends like a plate (staggered samples make its hinges oblique and its bending
up to 8× too stiff), and flat hull slivers on the film's edge are dropped.

Two sources of regions: rod polygons straight from geometry (crease polylines buffered
by the rod width) and a binary bitmap (pixel pitch in mm), vectorised by marching squares
at the half level and simplified by under a pixel. This module never imports a face, a
device or a simulator.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import Delaunay
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from pmt_lab.errors import BadInputError

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Constraint-recovery rounds before the mesher gives up.
MAX_SPLIT_ROUNDS = 12
#: Constraint vertices closer than this fraction of the rod step are merged.
MIN_VERTEX_SPACING = 0.12
#: Lattice points closer than this fraction of the edge length to a boundary are dropped.
BOUNDARY_CLEARANCE = 0.55
#: Triangles on the film's edge flatter than this (smallest altitude over longest edge)
#: are dropped: Delaunay closes nearly collinear outline samples with hull slivers whose
#: hinges are ~10¹⁰ N/mm stiff and ruin the conditioning of the solver's Hessian.
MIN_BOUNDARY_QUALITY = 1e-2


@dataclass
class FilmMesh:
    """A flat film mesh in the swollen (LCD) frame.

    Attributes
    ----------
    vertices : (n, 2) float
        Flat vertex positions, mm (swollen film, as the LCD saw it from above).
    faces : (m, 3) int
        Counter-clockwise triangles.
    rod : (m,) bool
        True for rod (exposed) triangles, False for membrane.
    unrecovered
        Boundary segments the mesher could not make edges (0: fully conforming).
    """

    vertices: FloatArray
    faces: IntArray
    rod: BoolArray
    unrecovered: int = 0

    @property
    def areas(self) -> FloatArray:
        """Flat triangle areas, mm², shape (m,)."""
        p = self.vertices[self.faces]
        d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        return np.asarray(0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]))

    @property
    def edge_length(self) -> float:
        """Mean edge length, mm."""
        p = self.vertices[self.faces]
        return float(np.mean(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2)))

    @property
    def rod_fraction(self) -> float:
        """Rod area over film area."""
        a = self.areas
        return float(a[self.rod].sum() / a.sum())


def _as_polygonal(geometry: BaseGeometry, name: str) -> MultiPolygon:
    parts = [g for g in getattr(geometry, "geoms", [geometry]) if isinstance(g, Polygon)]
    parts = [p for p in parts if not p.is_empty and p.area > 0]
    if not parts and name == "film":
        raise BadInputError("the film region is empty")
    return MultiPolygon(parts)


def _rings(geometry: MultiPolygon) -> list[FloatArray]:
    rings: list[FloatArray] = []
    for poly in geometry.geoms:
        rings.append(np.asarray(poly.exterior.coords)[:-1])
        rings.extend(np.asarray(r.coords)[:-1] for r in poly.interiors)
    return [r for r in rings if len(r) >= 3]


def _resample_ring(ring: FloatArray, step: float) -> FloatArray:
    """Points along a closed ring at most ``step`` apart, keeping its corners."""
    out = []
    nxt = np.roll(ring, -1, axis=0)
    for p, q in zip(ring, nxt, strict=True):
        n = max(int(np.ceil(np.linalg.norm(q - p) / step)), 1)
        t = np.arange(n)[:, None] / n
        out.append(p + t * (q - p))
    return np.vstack(out)


def _decimate(path: FloatArray, spacing: float) -> FloatArray:
    """Drop polyline vertices closer than ``spacing`` to the last kept one (ends kept):
    marching-squares caps and junctions otherwise leave vertices a few µm apart, which
    make sliver triangles."""
    if len(path) <= 2:
        return path
    keep = [0]
    for i in range(1, len(path) - 1):
        if np.linalg.norm(path[i] - path[keep[-1]]) >= spacing:
            keep.append(i)
    if len(keep) > 1 and np.linalg.norm(path[-1] - path[keep[-1]]) < spacing:
        keep.pop()
    keep.append(len(path) - 1)
    return np.asarray(path[keep])


def _resample_path(path: FloatArray, step: float) -> FloatArray:
    """Points along an open or closed polyline at most ``step`` apart, keeping its
    vertices (a closed path repeats its first point)."""
    out = []
    for p, q in zip(path[:-1], path[1:], strict=True):
        n = max(int(np.ceil(np.linalg.norm(q - p) / step)), 1)
        t = np.arange(n)[:, None] / n
        out.append(p + t * (q - p))
    out.append(path[-1:])
    return np.vstack(out)


def _align_rod_sides(
    paths: list[FloatArray], on_rod: list[bool], step: float, across: float
) -> list[FloatArray]:
    """Give every rod-boundary sample a partner straight across its rod.

    A rod strip is one triangle across. With the two sides sampled independently the
    triangles zigzag and every hinge inside the strip is oblique to the rod: the hinge
    energy of lengthwise bending comes out 8–14× plate theory, and changes with the
    rod edge. With samples facing each other the strip is a row of rectangles whose
    cross edges carry the bending (0.87–0.93 × plate theory at any rod edge, the
    cylinder calibration) and whose diagonals stay flat. So the foot of the
    perpendicular from each sample onto a parallel rod boundary within ``across`` mm is
    added to that boundary (samples closer than the merge spacing are not duplicated).

    Parameters
    ----------
    paths : list of (k, 2) float
        Resampled boundary polylines, mm (closed ones repeat their first point).
    on_rod
        Which paths are rod boundaries.
    step
        Rod edge length, mm.
    across
        Largest distance to the facing side, mm (about three rod widths).
    """
    rod_paths = [i for i, r in enumerate(on_rod) if r]
    if not rod_paths:
        return paths
    starts = np.vstack([paths[i][:-1] for i in rod_paths])
    ends = np.vstack([paths[i][1:] for i in rod_paths])
    seg_path = np.concatenate([np.full(len(paths[i]) - 1, i) for i in rod_paths])
    seg_index = np.concatenate([np.arange(len(paths[i]) - 1) for i in rod_paths])
    # samples with their tangent (mean direction of the two segments at them)
    samples, tangents = [], []
    for i in rod_paths:
        path = paths[i]
        d = np.diff(path, axis=0)
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        t = np.vstack([d[:1], d[:-1] + d[1:], d[-1:]])
        samples.append(path)
        tangents.append(t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300))
    pts = np.vstack(samples)
    tan = np.vstack(tangents)
    tree = shapely.STRtree(shapely.linestrings(np.stack([starts, ends], axis=1)))
    si, sj = tree.query(shapely.points(pts), predicate="dwithin", distance=across)
    a, ab = starts[sj], ends[sj] - starts[sj]
    length2 = np.einsum("ij,ij->i", ab, ab)
    t = np.einsum("ij,ij->i", pts[si] - a, ab) / np.maximum(length2, 1e-300)
    foot = a + t[:, None] * ab
    gap = foot - pts[si]
    dist = np.linalg.norm(gap, axis=1)
    unit_ab = ab / np.sqrt(np.maximum(length2, 1e-300))[:, None]
    unit_gap = gap / np.maximum(dist, 1e-300)[:, None]
    ok = (dist > MIN_VERTEX_SPACING * step) & (dist <= across) & (t > 0.0) & (t < 1.0)
    ok &= np.abs(np.einsum("ij,ij->i", tan[si], unit_gap)) < 0.3  # straight across
    cross = tan[si, 0] * unit_ab[:, 1] - tan[si, 1] * unit_ab[:, 0]
    ok &= np.abs(cross) < 0.3  # onto a parallel side
    si, sj, t, foot, dist = si[ok], sj[ok], t[ok], foot[ok], dist[ok]
    order = np.lexsort((dist, si))
    first = np.ones(len(order), dtype=bool)
    first[1:] = si[order][1:] != si[order][:-1]
    nearest = order[first]  # the facing side is the nearest parallel one
    # the side that comes first (path, then position) sets the samples of a facing
    # pair of sides; the other side's samples facing it give way to the feet
    sample_path = np.concatenate([np.full(len(paths[i]), i) for i in rod_paths])
    sample_index = np.concatenate([np.arange(len(paths[i])) for i in rod_paths])
    target_path, target_index = seg_path[sj[nearest]], seg_index[sj[nearest]]
    source = (sample_path[si[nearest]], sample_index[si[nearest]])
    master = (source[0] < target_path) | ((source[0] == target_path) & (source[1] < target_index))
    drop = {(int(source[0][k]), int(source[1][k])) for k in np.flatnonzero(~master)}
    added: dict[tuple[int, int], list[tuple[float, FloatArray]]] = {}
    for k in nearest[master]:
        key = (int(seg_path[sj[k]]), int(seg_index[sj[k]]))
        added.setdefault(key, []).append((float(t[k]), foot[k]))
    spacing = MIN_VERTEX_SPACING * step
    out = list(paths)
    for i in rod_paths:
        path = paths[i]
        d = np.diff(path, axis=0)
        turn = np.abs(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0])
        corner = np.ones(len(path), dtype=bool)  # ends and bends stay
        corner[1:-1] = turn > 1e-9 * np.maximum(np.einsum("ij,ij->i", d[:-1], d[:-1]), 1e-300)
        points = []
        for k in range(len(path) - 1):
            if corner[k] or (i, k) not in drop:
                points.append(path[k])
            for _, q in sorted(added.get((i, k), []), key=lambda item: item[0]):
                points.append(q)
        points.append(path[-1])
        kept = [points[0]]
        for q in points[1:-1]:
            if np.linalg.norm(q - kept[-1]) >= spacing:
                kept.append(q)
        if np.linalg.norm(points[-1] - kept[-1]) < spacing and len(kept) > 1:
            kept.pop()
        kept.append(points[-1])
        out[i] = np.asarray(kept)
    return out


def _hex_lattice(bounds: tuple[float, float, float, float], step: float) -> FloatArray:
    x0, y0, x1, y1 = bounds
    dy = step * np.sqrt(3.0) / 2.0
    rows = np.arange(y0, y1 + dy, dy)
    pts = []
    for i, y in enumerate(rows):
        xs = np.arange(x0 + (0.5 * step if i % 2 else 0.0), x1 + step, step)
        pts.append(np.column_stack([xs, np.full(len(xs), y)]))
    return np.vstack(pts)


def conforming_mesh(
    film: BaseGeometry,
    rods: BaseGeometry | None,
    edge_length: float,
    rod_edge_length: float | None = None,
) -> FilmMesh:
    """Triangulate the film so that rod boundaries are mesh edges.

    Parameters
    ----------
    film
        The film outline (shapely polygon(s)), mm, swollen frame. Rods sticking out of
        it are added to it.
    rods
        Exposed regions (shapely polygon(s)), mm, or None for an all-membrane film.
    edge_length
        Target membrane edge length, mm.
    rod_edge_length
        Target edge length along rod boundaries, mm (default ``0.75 * edge_length``).

    Returns
    -------
    mesh
        Conforming mesh; raises :class:`WorkFailedError` when the constraints cannot be
        recovered.
    """
    if not edge_length > 0:
        raise BadInputError(f"edge_length must be > 0 mm, got {edge_length}")
    rod_step = rod_edge_length if rod_edge_length is not None else 0.75 * edge_length
    film_g = shapely.make_valid(film)
    rod_g = shapely.make_valid(rods) if rods is not None else None
    if rod_g is not None and not rod_g.is_empty:
        film_g = shapely.union(film_g, rod_g)
        rod_g = shapely.intersection(rod_g, film_g)
    # one precision grid so shared boundary pieces coincide exactly
    grid = 1e-5 * max(edge_length, 1.0)
    film_mp = _as_polygonal(shapely.set_precision(film_g, grid), "film")
    rod_mp = (
        _as_polygonal(shapely.set_precision(rod_g, grid), "rods")
        if rod_g is not None
        else MultiPolygon()
    )
    # constraint lines: the film outline and the rod outlines, noded together so that
    # pieces they share appear once; rod pieces are sampled at the rod step
    lines = (
        shapely.line_merge(shapely.union(film_mp.boundary, rod_mp.boundary))
        if len(rod_mp.geoms)
        else film_mp.boundary
    )
    rod_lines = rod_mp.boundary.buffer(1e-6 * edge_length) if len(rod_mp.geoms) else None
    paths: list[FloatArray] = []
    on_rod: list[bool] = []
    for piece in getattr(lines, "geoms", [lines]):
        coords = np.asarray(piece.coords)
        if len(coords) < 2:
            continue
        rod_piece = rod_lines is not None and bool(rod_lines.contains(piece))
        coords = _decimate(coords, MIN_VERTEX_SPACING * rod_step)
        paths.append(_resample_path(coords, rod_step if rod_piece else edge_length))
        on_rod.append(rod_piece)
    if len(rod_mp.geoms):
        width = 2.0 * rod_mp.area / max(rod_mp.length, 1e-12)  # a strip's width
        paths = _align_rod_sides(paths, on_rod, rod_step, min(0.75 * rod_step, 3.0 * width))
    pts_list: list[FloatArray] = []
    segs_list: list[IntArray] = []
    offset = 0
    for path in paths:
        idx = offset + np.arange(len(path))
        segs_list.append(np.column_stack([idx[:-1], idx[1:]]))
        pts_list.append(path)
        offset += len(path)
    boundary_pts = np.vstack(pts_list)
    segments = np.vstack(segs_list)
    # merge coincident samples (rod outlines running along the film outline)
    key = np.round(boundary_pts / (1e-6 * max(edge_length, 1.0))).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    boundary_pts = boundary_pts[first]
    segments = inverse.reshape(-1)[segments]
    segments = segments[segments[:, 0] != segments[:, 1]]
    segments = np.unique(np.sort(segments, axis=1), axis=0)
    # interior lattice, clear of every boundary
    lattice = _hex_lattice(film_mp.bounds, edge_length)
    inside = shapely.contains_xy(film_mp, lattice[:, 0], lattice[:, 1])
    lattice = lattice[inside]
    edges_g = (
        shapely.union(film_mp.boundary, rod_mp.boundary)
        if len(rod_mp.geoms)
        else (film_mp.boundary)
    )
    clear = shapely.distance(shapely.points(lattice), edges_g) > BOUNDARY_CLEARANCE * min(
        edge_length, max(rod_step, edge_length)
    )
    lattice = lattice[clear]
    points = np.vstack([boundary_pts, lattice])
    faces, points, unrecovered = _conform(points, segments)
    centroids = points[faces].mean(axis=1)
    keep = shapely.contains_xy(film_mp, centroids[:, 0], centroids[:, 1])
    faces = faces[keep]
    centroids = centroids[keep]
    rod = (
        shapely.contains_xy(rod_mp, centroids[:, 0], centroids[:, 1])
        if len(rod_mp.geoms)
        else np.zeros(len(faces), dtype=bool)
    )
    used, faces = np.unique(faces, return_inverse=True)
    faces = faces.reshape(-1, 3)
    points = points[used]
    # counter-clockwise
    p = points[faces]
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    cw = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] < 0
    faces[cw] = faces[cw][:, [0, 2, 1]]
    mesh = FilmMesh(
        np.asarray(points, np.float64), faces.astype(np.int64), np.asarray(rod), unrecovered
    )
    mesh = _drop_boundary_slivers(mesh)
    logger.info(
        "film mesh: %d vertices, %d triangles (%d rod), mean edge %.3f mm",
        len(mesh.vertices),
        len(mesh.faces),
        int(mesh.rod.sum()),
        mesh.edge_length,
    )
    return mesh


def face_quality(vertices: FloatArray, faces: IntArray) -> FloatArray:
    """Smallest altitude over longest edge of each triangle (equilateral: 0.87), (m,)."""
    p = vertices[faces]
    longest = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2).max(axis=1)
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    return np.asarray(2.0 * area / np.maximum(longest, 1e-300) ** 2)


def _drop_boundary_slivers(mesh: FilmMesh) -> FilmMesh:
    """Remove flat triangles on the film's edge (and degenerate ones anywhere).

    A sliver whose long edge is on the boundary is dropped when its third vertex is not
    yet on the boundary (so the mesh stays manifold); the outline moves by the sliver's
    altitude, under 1 % of its edge. Repeated until none is left.
    """
    faces, rod = mesh.faces, mesh.rod
    for _ in range(MAX_SPLIT_ROUNDS):
        quality = face_quality(mesh.vertices, faces)
        on_edge = open_face_edges(faces)
        boundary_vertex = np.zeros(len(mesh.vertices), dtype=bool)
        boundary_vertex[faces[on_edge]] = True
        boundary_vertex[np.roll(faces, -1, axis=1)[on_edge]] = True
        opposite = np.roll(faces, -2, axis=1)
        free_apex = on_edge & ~boundary_vertex[opposite]
        sliver = (quality < MIN_BOUNDARY_QUALITY) & free_apex.any(axis=1)
        sliver |= quality <= 1e-12
        if not sliver.any():
            break
        logger.debug("mesher: dropping %d boundary slivers", int(sliver.sum()))
        faces, rod = faces[~sliver], rod[~sliver]
    used, faces = np.unique(faces, return_inverse=True)
    return FilmMesh(mesh.vertices[used], faces.reshape(-1, 3), rod, mesh.unrecovered)


def _conform(points: FloatArray, segments: IntArray) -> tuple[IntArray, FloatArray, int]:
    """Delaunay triangulation with the segments as edges, by midpoint splitting.

    Splitting converges except where two constraint lines meet at a very small angle
    (a rod cap grazing the outline); once the count of missing segments stops falling
    the best triangulation is kept and the number still missing is returned.
    """
    pts = points.copy()
    segs = segments.copy()
    best: tuple[int, IntArray, FloatArray] | None = None
    stalled = 0
    for _ in range(MAX_SPLIT_ROUNDS):
        tri = Delaunay(pts)
        faces = np.asarray(tri.simplices, dtype=np.int64)
        e = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        e = np.sort(e, axis=1)
        n = len(pts)
        have = np.unique(e[:, 0] * n + e[:, 1])
        s = np.sort(segs, axis=1)
        missing = ~np.isin(s[:, 0] * n + s[:, 1], have)
        count = int(missing.sum())
        if best is None or count < best[0]:
            best, stalled = (count, faces, pts), 0
        else:
            stalled += 1
        if count == 0 or stalled >= 2:
            break
        logger.debug("mesher: %d constraint segments missing", count)
        bad = segs[missing]
        mids = 0.5 * (pts[bad[:, 0]] + pts[bad[:, 1]])
        new = n + np.arange(len(bad))
        pts = np.vstack([pts, mids])
        segs = np.vstack(
            [segs[~missing], np.column_stack([bad[:, 0], new]), np.column_stack([new, bad[:, 1]])]
        )
    assert best is not None
    if best[0]:
        logger.warning("mesher: %d boundary segments not recovered (small angles)", best[0])
    return best[1], best[2], best[0]


def bitmap_regions(
    bitmap: ArrayLike, pixel_pitch_mm: float, simplify_px: float = 1.0
) -> MultiPolygon:
    """Vectorise exposed pixels into polygons, mm.

    Parameters
    ----------
    bitmap : (h, w) bool
        True where the LCD exposed, as seen from above the LCD (row 0 at the top).
    pixel_pitch_mm
        Pixel pitch, mm.
    simplify_px
        Douglas-Peucker tolerance, pixels: removes the pixel staircase.

    Returns
    -------
    rods
        Exposed regions in a frame with x to the right and y up, origin at the image's
        lower-left corner, mm.
    """
    import contourpy

    image = np.asanyarray(bitmap).astype(bool)
    if image.ndim != 2:
        raise BadInputError(f"bitmap must be 2-D (h, w), got shape {image.shape}")
    if not pixel_pitch_mm > 0:
        raise BadInputError(f"pixel_pitch_mm must be > 0, got {pixel_pitch_mm}")
    rows, cols = np.nonzero(image)
    if len(rows) == 0:
        return MultiPolygon()
    r0, c0 = int(rows.min()) - 1, int(cols.min()) - 1
    crop = np.zeros((int(rows.max()) - r0 + 2, int(cols.max()) - c0 + 2), dtype=np.float64)
    crop[rows - r0, cols - c0] = 1.0
    # filled marching squares at the half level: outer rings with their holes
    gen = contourpy.contour_generator(z=crop, fill_type="OuterOffset")
    filled = gen.filled(0.5, 2.0)
    points, offsets = filled[0], filled[1]
    height = image.shape[0]
    polys = []
    for xy_raw, off_raw in zip(points, offsets, strict=True):
        xy = np.asarray(xy_raw, dtype=np.float64)
        off = np.asarray(off_raw, dtype=np.int64)
        x = (xy[:, 0] + c0 + 0.5) * pixel_pitch_mm
        y = (height - (xy[:, 1] + r0) - 0.5) * pixel_pitch_mm
        ring_xy = np.column_stack([x, y])
        rings = [ring_xy[int(i) : int(j)] for i, j in zip(off[:-1], off[1:], strict=True)]
        rings = [r for r in rings if len(r) >= 4]
        if not rings:
            continue
        polys.append(shapely.make_valid(Polygon(rings[0], rings[1:])))
    region: BaseGeometry = shapely.union_all(polys) if polys else Polygon()
    region = shapely.simplify(region, simplify_px * pixel_pitch_mm, preserve_topology=True)
    region = shapely.set_precision(region, 1e-4)
    return _as_polygonal(shapely.make_valid(region), "rods")


def polyline_rods(polylines: list[FloatArray], width: float, quad_segs: int = 2) -> MultiPolygon:
    """Rods of a given width around polylines (round joins and caps), mm."""
    lines = shapely.multilinestrings([np.asarray(p) for p in polylines])
    region = shapely.buffer(lines, 0.5 * width, quad_segs=quad_segs)
    region = shapely.simplify(region, 0.02 * width, preserve_topology=True)
    return _as_polygonal(region, "rods")


def open_face_edges(faces: IntArray) -> NDArray[np.bool_]:
    """Which edges of each face no other face shares, shape (m, 3).

    Edge ``k`` of a face runs from its corner ``k`` to corner ``k + 1``; the corner
    opposite it is ``k + 2``. Applied to a subset of faces (e.g. the rod triangles) it
    finds the subset's own boundary.
    """
    e = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2), axis=2).reshape(-1, 2)
    _, inverse, count = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    return np.asarray(count[inverse.reshape(-1)] == 1).reshape(-1, 3)


def boundary_edges(faces: IntArray) -> IntArray:
    """Edges with one face, shape (b, 2)."""
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    return np.asarray(uniq[count == 1])


def hinges(faces: IntArray) -> tuple[IntArray, IntArray]:
    """Interior edges as hinges.

    Returns
    -------
    hinge : (e, 4) int
        ``(i, j, k, l)``: edge ``i -> j`` of face ``(i, j, k)`` and ``j -> i`` of face
        ``(j, i, l)``.
    hinge_faces : (e, 2) int
        The two faces.
    """
    m = len(faces)
    src = faces.reshape(-1)
    dst = np.roll(faces, -1, axis=1).reshape(-1)
    opp = np.roll(faces, -2, axis=1).reshape(-1)
    face_of = np.repeat(np.arange(m), 3)
    n = int(faces.max()) + 1
    key = src * n + dst
    twin_key = dst * n + src
    order = np.argsort(key)
    pos = np.searchsorted(key[order], twin_key)
    pos = np.clip(pos, 0, len(key) - 1)
    found = key[order][pos] == twin_key
    twin = np.where(found, order[pos], -1)
    sel = found & (src < dst)
    h = np.flatnonzero(sel)
    t = twin[h]
    hinge = np.column_stack([src[h], dst[h], opp[h], opp[t]])
    return hinge.astype(np.int64), np.column_stack([face_of[h], face_of[t]]).astype(np.int64)
