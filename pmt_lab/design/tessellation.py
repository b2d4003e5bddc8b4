"""
tessellation.py
---------------

The star-tuck generalized Resch tessellation of a target mesh, star-down.

Construction (Tachi 2013's idea; the concrete geometry is the "star origamize" of
Crane, restated): every target face f becomes a *surface polygon*, the face scaled by
``1 - shrink`` about its centroid, with corner ``b(f, v) = v + shrink (c_f - v)``. Every
target vertex v with at least one interior edge gets an *apex*
``t(v) = v - offset * mean_edge(v) * n_v`` behind the surface (star-down). Every interior
target edge {v, w} gets four tuck triangles: for each end v (other end w), with P the face
holding the directed edge w -> v and Q the face holding v -> w, a *wall*
``(t(v), b(P, v), b(P, w))`` under P's shrunk edge and a *diagonal*
``(t(v), b(P, w), b(Q, v))`` across the gap. Boundary target edges get no tuck.

Crease classes (they decide mountain/valley, see :mod:`pmt_lab.design.materials`):
``OUTLINE`` surface-polygon edge, ``NEAR_SPOKE`` apex to a corner at the same target
vertex, ``FAR_SPOKE`` apex to a corner at the neighbouring vertex, ``GAP_DIAGONAL``
corner to corner across the gap.

Split boundary stars (``split_boundary_stars``, the full perimeter): a boundary vertex
gets one apex per interior edge instead of one shared partial star, so each boundary
tuck is the wall and diagonal of one gap, between two consecutive corners on the
outline.

Truncated star (``truncate > 0``, interior vertices only): the apex becomes a flat cap
whose corners are ``t(v) + truncate * R(w - v)`` for each neighbour w (R: rotation by
``twist`` about the vertex normal). The tucks hang from the cap corners, a triangle
``(c(v, x), b(Q, v), c(v, y))`` joins consecutive cap corners below each face Q, and the cap
is a fan from ``t(v)`` whose spokes (``CAP_SPOKE``) are held flat by the solver;
``CAP_OUTLINE`` is the cap's rim.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from pmt_lab.design.geometry import (
    FloatArray,
    IntArray,
    Topology,
    edge_lengths,
    topology,
    vertex_normals,
)
from pmt_lab.design.targets import Target
from pmt_lab.errors import BadInputError

logger = logging.getLogger(__name__)

# face kinds
SURFACE, WALL, DIAGONAL, CAP_FACE = 0, 1, 2, 3
# vertex kinds
CORNER, APEX, CAP = 0, 1, 2
# crease classes
OUTLINE, NEAR_SPOKE, FAR_SPOKE, GAP_DIAGONAL, CAP_OUTLINE, CAP_SPOKE = 0, 1, 2, 3, 4, 5
CLASS_NAMES = (
    "outline",
    "near_spoke",
    "far_spoke",
    "gap_diagonal",
    "cap_outline",
    "cap_spoke",
)
#: Classes that stay flat (triangulation edges of a truncated star's cap).
FLAT_CLASSES = (CAP_SPOKE,)


@dataclass(frozen=True)
class TessellationParameters:
    """Parameters of the star-tuck construction.

    Attributes
    ----------
    shrink
        Fraction by which each surface polygon is shrunk towards its centroid
        (0 < shrink < 0.5); sets the tuck width, hence the flat material budget.
    offset
        Initial apex depth behind the surface in units of the mean edge length at the
        vertex (> 0); the solver then sets the depth that makes the star developable.
    boundary_stars
        Give boundary target vertices a star. Without them the interior edges at a
        boundary vertex get only the half tuck of their interior end, and the outline
        consists of surface-polygon edges and gap diagonals only: rigid mountain edges
        whose flat length equals their 3D length (the full perimeter's fallback).
    truncate
        Cap size of truncated interior stars as a fraction of the edge (0: plain star,
        < 0.5).
    twist_deg
        Rotation of the cap corners about the vertex normal, degrees (|twist| < 60).
    split_boundary_stars
        With boundary stars: one apex per interior edge at a boundary vertex instead of
        one shared partial star, so every boundary tuck is a two-triangle fan between
        two consecutive corners (the full perimeter, which solves each of them flat with
        its apex on the outline; with a shared apex the corners between its tucks
        cannot stay developable once the outline is straight). A split apex starts
        behind the midpoint of its two outline corners at the star's depth.
    """

    shrink: float = 0.2
    offset: float = 0.6
    boundary_stars: bool = True
    truncate: float = 0.0
    twist_deg: float = 0.0
    split_boundary_stars: bool = False

    def __post_init__(self) -> None:
        if not 0.0 < self.shrink < 0.5:
            raise BadInputError(f"shrink must be in (0, 0.5), got {self.shrink}")
        if not 0.0 < self.offset <= 3.0:
            raise BadInputError(f"offset must be in (0, 3], got {self.offset}")
        if not 0.0 <= self.truncate < 0.5:
            raise BadInputError(f"truncate must be in [0, 0.5), got {self.truncate}")
        if not -60.0 < self.twist_deg < 60.0:
            raise BadInputError(f"twist_deg must be in (-60, 60) degrees, got {self.twist_deg}")


@dataclass(frozen=True)
class Tessellation:
    """A star-tuck tessellation (initial 3D state).

    Attributes
    ----------
    vertices : (n, 3) float
        Initial positions, mm.
    faces : (m, 3) int
        Triangles, oriented like the target.
    face_kind : (m,) int
        ``SURFACE``, ``WALL`` or ``DIAGONAL``.
    vertex_kind : (n,) int
        ``CORNER`` or ``APEX``.
    vertex_target : (n,) int
        Target vertex each corner or apex belongs to.
    corner_face : (n,) int
        Target face of each corner (-1 for apexes).
    edge_class : (e,) int
        Crease class of every edge in ``topo.edges`` order.
    topo
        Edge tables.
    target
        The target the tessellation was built on.
    parameters
        Construction parameters.
    """

    vertices: FloatArray
    faces: IntArray
    face_kind: IntArray
    vertex_kind: IntArray
    vertex_target: IntArray
    corner_face: IntArray
    edge_class: IntArray
    topo: Topology
    target: Target
    parameters: TessellationParameters = field(default_factory=TessellationParameters)

    @property
    def surface_faces(self) -> IntArray:
        """(k, 3) int: the surface polygons (one per target face, same order)."""
        return np.asarray(self.faces[self.face_kind == SURFACE])

    @property
    def corners(self) -> IntArray:
        """(k,) int: indices of the surface-polygon corners."""
        return np.flatnonzero(self.vertex_kind == CORNER)


def build(target: Target, parameters: TessellationParameters | None = None) -> Tessellation:
    """Build the star-down star-tuck tessellation of a target.

    Parameters
    ----------
    target
        Validated target disk, mm.
    parameters
        Construction parameters; defaults if omitted.

    Returns
    -------
    tessellation
        The initial 3D state with its crease classes.
    """
    parameters = parameters or TessellationParameters()
    tv = np.asanyarray(target.vertices, dtype=np.float64)
    tf = np.asanyarray(target.faces, dtype=np.int64)
    ttopo = topology(tf, len(tv))
    m = len(tf)

    # surface-polygon corners: corner (f, k) has index 3 f + k
    centroid = tv[tf].mean(axis=1)
    corners = tv[tf] + parameters.shrink * (centroid[:, None, :] - tv[tf])
    corner_pos = {(int(f), int(tf[f, k])): 3 * f + k for f in range(m) for k in range(3)}

    interior = ttopo.interior_edge
    has_star = np.zeros(len(tv), dtype=bool)
    has_star[ttopo.edges[interior].reshape(-1)] = True
    split = np.zeros(len(tv), dtype=bool)
    if not parameters.boundary_stars:
        has_star &= ~ttopo.boundary_vertex
    elif parameters.split_boundary_stars:
        split = has_star & ttopo.boundary_vertex
        has_star &= ~split
    apex_index = np.full(len(tv), -1, dtype=np.int64)
    apex_index[has_star] = 3 * m + np.arange(int(has_star.sum()))

    # apex depth from the mean length of the edges at each vertex
    lengths = edge_lengths(tv, ttopo.edges)
    sums = np.bincount(ttopo.edges.reshape(-1), np.repeat(lengths, 2), minlength=len(tv))
    counts = np.bincount(ttopo.edges.reshape(-1), minlength=len(tv))
    mean_edge = sums / np.maximum(counts, 1)
    normals = vertex_normals(tv, tf)
    apexes = tv - parameters.offset * mean_edge[:, None] * normals

    vertices_list = [corners.reshape(-1, 3), apexes[has_star]]
    kind_list = [np.zeros(3 * m, np.int64), np.ones(int(has_star.sum()), np.int64)]
    target_list = [tf.reshape(-1), np.flatnonzero(has_star)]
    # truncated interior stars: one cap corner per (vertex, neighbour)
    cap_index: dict[tuple[int, int], int] = {}
    if parameters.truncate > 0:
        truncated = has_star & ~ttopo.boundary_vertex
        twist = np.radians(parameters.twist_deg)
        caps = []
        next_id = 3 * m + int(has_star.sum())
        for a, b in ttopo.edges[interior].tolist():
            for v, w in ((a, b), (b, a)):
                if not truncated[v]:
                    continue
                axis = -normals[v]
                d = tv[w] - tv[v]
                # Rodrigues: rotate d by the twist about the (downward) vertex normal
                d = (
                    d * np.cos(twist)
                    + np.cross(axis, d) * np.sin(twist)
                    + axis * (axis @ d) * (1.0 - np.cos(twist))
                )
                caps.append(apexes[v] + parameters.truncate * d)
                cap_index[(v, w)] = next_id
                next_id += 1
                target_list.append(np.array([v]))
        if caps:
            vertices_list.append(np.asarray(caps))
            kind_list.append(np.full(len(caps), CAP, np.int64))
    first_split = sum(len(v) for v in vertices_list)
    split_apexes: list[FloatArray] = []
    split_index: dict[tuple[int, int], int] = {}
    if np.any(split):
        corners_flat = corners.reshape(-1, 3)
        for (a, b, _, _), (f0, f1) in zip(
            ttopo.hinge[interior], ttopo.edges_faces[interior], strict=True
        ):
            for v, w, p_face, q_face in ((b, a, f0, f1), (a, b, f1, f0)):
                if not split[v]:
                    continue
                bpv = corners_flat[corner_pos[(int(p_face), int(v))]]
                bqv = corners_flat[corner_pos[(int(q_face), int(v))]]
                depth = parameters.offset * mean_edge[v] * normals[v]
                split_index[(int(v), int(w))] = first_split + len(split_apexes)
                split_apexes.append(0.5 * (bpv + bqv) - depth)
                target_list.append(np.array([v]))
        vertices_list.append(np.asarray(split_apexes))
        kind_list.append(np.full(len(split_apexes), APEX, np.int64))
    vertices = np.concatenate(vertices_list)
    vertex_kind = np.concatenate(kind_list)
    vertex_target = np.concatenate(target_list).astype(np.int64)
    corner_face = np.concatenate([np.repeat(np.arange(m), 3), -np.ones(len(vertices) - 3 * m)])

    faces = [np.arange(3 * m).reshape(m, 3)]
    kinds = [np.full(m, SURFACE)]
    tucks = []
    # below each face Q at a truncated vertex: the rim triangle and the cap triangle
    for f, tri in enumerate(tf.tolist()):
        for k, v in enumerate(tri):
            x, y = tri[(k + 1) % 3], tri[(k + 2) % 3]
            if (v, x) in cap_index and (v, y) in cap_index:
                cx, cy = cap_index[(v, x)], cap_index[(v, y)]
                tucks.append((cx, corner_pos[(f, v)], cy, WALL))
                tucks.append((int(apex_index[v]), cx, cy, CAP_FACE))
    for (a, b, _, _), (f0, f1) in zip(
        ttopo.hinge[interior], ttopo.edges_faces[interior], strict=True
    ):
        # face f0 holds a -> b, face f1 holds b -> a
        for v, w, p_face, q_face in ((b, a, f0, f1), (a, b, f1, f0)):
            key = (int(v), int(w))
            t = split_index.get(key, cap_index.get(key, int(apex_index[v])))
            if t < 0:
                continue  # boundary vertex without a star
            bpv = corner_pos[(int(p_face), int(v))]
            bpw = corner_pos[(int(p_face), int(w))]
            bqv = corner_pos[(int(q_face), int(v))]
            tucks.append((t, bpv, bpw, WALL))
            tucks.append((t, bpw, bqv, DIAGONAL))
    tuck_arr = np.asarray(tucks, dtype=np.int64).reshape(-1, 4)
    faces.append(tuck_arr[:, :3])
    kinds.append(tuck_arr[:, 3])
    all_faces = np.concatenate(faces).astype(np.int64)
    face_kind = np.concatenate(kinds).astype(np.int64)
    topo = topology(all_faces, len(vertices))
    edge_class = classify_edges(topo.edges, vertex_kind, vertex_target, corner_face)
    logger.debug(
        "star-tuck: %d vertices, %d faces, %d edges", len(vertices), len(all_faces), len(topo.edges)
    )
    return Tessellation(
        vertices=vertices,
        faces=all_faces,
        face_kind=face_kind,
        vertex_kind=vertex_kind,
        vertex_target=vertex_target,
        corner_face=corner_face.astype(np.int64),
        edge_class=edge_class,
        topo=topo,
        target=target,
        parameters=parameters,
    )


def classify_edges(
    edges: IntArray, vertex_kind: IntArray, vertex_target: IntArray, corner_face: IntArray
) -> IntArray:
    """Crease class of each edge from the kinds of its end points.

    Parameters
    ----------
    edges : (e, 2) int
    vertex_kind, vertex_target, corner_face : (n,) int
        As in :class:`Tessellation`.

    Returns
    -------
    edge_class : (e,) int
        ``OUTLINE``, ``NEAR_SPOKE``, ``FAR_SPOKE`` or ``GAP_DIAGONAL``.
    """
    a, b = edges[:, 0], edges[:, 1]
    ka, kb = vertex_kind[a], vertex_kind[b]
    if np.any((ka == APEX) & (kb == APEX)):
        raise ValueError("two apexes share an edge: the tessellation is malformed")
    spoke = (ka != CORNER) ^ (kb != CORNER)  # apex or cap corner to a surface corner
    same_target_vertex = vertex_target[a] == vertex_target[b]
    same_face = corner_face[a] == corner_face[b]
    cls = np.where(
        spoke,
        np.where(same_target_vertex, NEAR_SPOKE, FAR_SPOKE),
        np.where(same_face, OUTLINE, GAP_DIAGONAL),
    )
    cls = np.where((ka == CAP) & (kb == CAP), CAP_OUTLINE, cls)
    cls = np.where(((ka == APEX) & (kb == CAP)) | ((ka == CAP) & (kb == APEX)), CAP_SPOKE, cls)
    return np.asarray(cls, dtype=np.int64)
