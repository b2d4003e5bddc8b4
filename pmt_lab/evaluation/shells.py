"""
shells.py
---------
Distance from the target's free edge and the mean deviation in edge shells.

The paper reports the mean deviation in 2 mm shells of distance from the target's free
edge: how well the rim, where the perimeter treatment acts, holds its shape compared
with the interior. Each scan vertex is placed at its closest point on the target; the
edge distance is measured there, from that point to the target's boundary.

Two measures are offered. ``"euclidean"`` (the default) is the exact straight-line
distance in 3D from the closest target point to the nearest boundary segment.
``"geodesic"`` is the distance along the target surface, approximated by multi-source
Dijkstra over the mesh edges from the boundary vertices and interpolated linearly inside
each face; edge paths zig-zag, so it is longer than the true geodesic, typically by
~2 % and by up to ~9 % in unlucky directions (measured on a ring-triangulated cap in the
tests); linear interpolation can also fall slightly short near a maximum of the
distance, e.g. a dome's apex. On gently curved films (dome, saddle) the two agree
closely near the rim; on a curling patch (gyroid) only the geodesic follows the film.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from itertools import chain
from typing import Any, Literal

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from pmt_lab.evaluation.tolerances import tol

logger = logging.getLogger(__name__)

EdgeMetric = Literal["euclidean", "geodesic"]


def boundary_edges(faces: ArrayLike) -> NDArray[np.int64]:
    """Edges used by exactly one face: the free edge of an open sheet.

    Parameters
    ----------
    faces : (m, 3) int
      Triangles.

    Returns
    -------
    edges : (b, 2) int
      Vertex index pairs, each sorted, in lexicographic order.
    """
    f = np.asanyarray(faces, dtype=np.int64)
    if f.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    edges = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(f.max()) + 1
    # One int64 key per edge, ordered as (lo, hi) rows: a 1-D sort instead of
    # np.unique(axis=0), which sorts rows as opaque records and is ten times slower.
    key = np.sort(edges.min(axis=1) * n + edges.max(axis=1))
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    single = key[starts[counts == 1]]
    return np.column_stack([single // n, single % n]).astype(np.int64)


def distance_to_segments(
    points: ArrayLike, starts: ArrayLike, ends: ArrayLike
) -> NDArray[np.float64]:
    """Exact distance from each point to the nearest of a set of segments.

    A KD-tree over segment midpoints proposes candidates; as for faces, a segment not
    examined is at least ``|p - m_k| - L/2`` away (``L`` the longest segment), so the
    search widens until that bound certifies the answer.

    Parameters
    ----------
    points : (n, 3) float
      Query points, mm.
    starts, ends : (s, 3) float
      Segment end points, mm.

    Returns
    -------
    distance : (n,) float
      Distance to the nearest segment, mm.
    """
    p = np.asanyarray(points, dtype=np.float64)
    a = np.asanyarray(starts, dtype=np.float64)
    b = np.asanyarray(ends, dtype=np.float64)
    if len(a) == 0:
        raise ValueError("no segments")
    mid = (a + b) / 2.0
    half = float(np.linalg.norm(b - a, axis=1).max()) / 2.0
    tree = cKDTree(mid)
    out = np.full(len(p), np.inf)
    # Blocks keep the (points, k, 3) temporaries small when k has to grow (points near
    # the middle of a round film are almost equidistant from the whole rim).
    for start in range(0, len(p), 4096):
        block = np.arange(start, min(start + 4096, len(p)))
        k = 8
        while len(block):
            k = min(k, len(a))
            q = p[block]
            dm, idx = tree.query(q, k=k)
            dm = np.asarray(dm, dtype=np.float64).reshape(len(block), k)
            idx = np.asarray(idx, dtype=np.int64).reshape(len(block), k)
            sa, ab = a[idx], b[idx] - a[idx]
            length2 = np.einsum("ijk,ijk->ij", ab, ab)
            rel = q[:, None, :] - sa
            t = np.clip(
                np.einsum("ijk,ijk->ij", rel, ab) / np.where(length2 > 0, length2, 1.0),
                0.0,
                1.0,
            )
            d = np.linalg.norm(rel - t[..., None] * ab, axis=2).min(axis=1)
            done = (k == len(a)) | (d <= dm[:, -1] - half)
            out[block[done]] = d[done]
            block = block[~done]
            k *= 4
    return out


def edge_distance_euclidean(
    target: trimesh.Trimesh,
    points_on_target: ArrayLike,
    faces: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Straight-line distance from points on the target to its free edge, mm (exact).

    One-shot form of `FreeEdge` (which see); with ``faces`` (the face each point lies on)
    the fast per-face search is used, without them `distance_to_segments`.

    Parameters
    ----------
    target : trimesh.Trimesh
      Target mesh (an open sheet), mm.
    points_on_target : (n, 3) float
      Points on the target surface (the closest points of the scan vertices), mm.
    faces : (n,) int, optional
      The target face each point lies on.

    Returns
    -------
    distance : (n,) float
      Distance to the nearest boundary segment, mm.

    Raises
    ------
    ValueError
      The target has no free edge.
    """
    return FreeEdge(target.vertices, target.faces).distance(points_on_target, faces)


class FreeEdge:
    """A target's free edge, prepared for exact straight-line distance queries.

    For points on known faces the search is done per face: each face gets the short
    list of boundary segments that can be nearest to some point of it
    (`_face_candidates`: a distance band around the centroid, then a convexity test that
    drops every segment provably farther than the centroid's nearest one over the whole
    face), and each point is compared with its face's list only; the result is exact.
    The lists depend on the target alone, so they can be built (`prepare`) before the
    points are known, e.g. while the scan is registered.

    Parameters
    ----------
    vertices : (v, 3) float
      Target vertices (an open sheet), mm.
    faces : (m, 3) int
      Target triangles.

    Raises
    ------
    ValueError
      The target has no free edge (it is closed).
    """

    def __init__(self, vertices: ArrayLike, faces: ArrayLike) -> None:
        # Plain arrays, not the trimesh object: the pipeline builds this on a worker
        # thread, and trimesh's property cache is not thread-safe.
        self._vertices = np.array(vertices, dtype=np.float64)
        self._faces = np.array(faces, dtype=np.int64)
        edges = boundary_edges(self._faces)
        if len(edges) == 0:
            raise ValueError("the target has no free edge (it is closed)")
        #: (s, 3) start and end of each boundary segment, mm.
        self.starts = self._vertices[edges[:, 0]]
        self.ends = self._vertices[edges[:, 1]]
        self._ab = self.ends - self.starts
        length2 = np.einsum("ij,ij->i", self._ab, self._ab)
        self._inv_l2 = np.divide(1.0, length2, out=np.zeros_like(length2), where=length2 > 0.0)
        self._lists: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None = None

    def prepare(self) -> FreeEdge:
        """Build the per-face candidate lists now (else on the first per-face query)."""
        self._candidate_lists()
        return self

    def _candidate_lists(
        self,
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """Per face: candidate count, first slot; and the segment of every slot."""
        if self._lists is None:
            counts, flat = _face_candidates(
                self._vertices[self._faces], self.starts, self._ab, self._inv_l2
            )
            start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
            self._lists = counts, start, flat
            logger.debug(
                "free edge: %d segments, %.1f candidates per face",
                len(self.starts),
                float(counts.mean()),
            )
        return self._lists

    def distance(
        self, points_on_target: ArrayLike, faces: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Distance from each point to the nearest boundary segment, mm (exact).

        Parameters
        ----------
        points_on_target : (n, 3) float
          Points on the target surface, mm.
        faces : (n,) int, optional
          The target face each point lies on (the fast path, exact for points on their
          faces, as closest points are); without them every point is searched over the
          whole edge (`distance_to_segments`).

        Returns
        -------
        distance : (n,) float
          Distance to the nearest boundary segment, mm.
        """
        p = np.asanyarray(points_on_target, dtype=np.float64)
        if faces is None:
            return distance_to_segments(p, self.starts, self.ends)
        face_of = np.asanyarray(faces, dtype=np.int64)
        counts, start, flat = self._candidate_lists()
        return _distance_by_face(
            p, face_of, counts, start, self.starts[flat], self._ab[flat], self._inv_l2[flat]
        )


def _segment_offset(
    q: NDArray[np.float64],
    a: NDArray[np.float64],
    ab: NDArray[np.float64],
    inv_l2: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``q - closest point of segment (a, a + ab)``, row by row, (n, 3) mm."""
    rel = q - a
    t = np.clip(np.einsum("ij,ij->i", rel, ab) * inv_l2, 0.0, 1.0)
    return np.asarray(rel - t[:, None] * ab, dtype=np.float64)


def _face_candidates(
    tri: NDArray[np.float64],
    a: NDArray[np.float64],
    seg_ab: NDArray[np.float64],
    inv_l2: NDArray[np.float64],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """For each face, the boundary segments that can be nearest to some point of it.

    Three exact filters, each keeping every segment that can be nearest somewhere on the
    face (``c`` the centroid, ``R`` the corner radius, ``e`` the edge distance, ``s0``
    the segment nearest to ``c``):

    1. a ball query over segment midpoints of radius ``u + 2R + L/2`` (``u >= e(c)`` the
       distance to the segment of the nearest midpoint, ``L`` the longest segment);
    2. the band ``d(c, s) <= e(c) + 2R`` (``d(p, s) >= d(c, s) - R`` and
       ``e(p) <= e(c) + R`` for ``p`` on the face);
    3. the convexity test: the distance to a segment is convex, so on the face
       ``d(x, s) >= d(c, s) + g_s · (x - c)`` (its tangent plane at ``c``, ``g_s`` the
       unit gradient) and ``d(x, s0) <= Σ β_k d(v_k, s0)`` (``β`` the barycentric
       coordinates of ``x``); both bounds are linear in ``β``, so if the first exceeds
       the second at all three corners ``v_k``, ``s`` is farther than ``s0`` everywhere
       on the face and never nearest.

    The band alone keeps every segment within ``2R`` of the nearest, which near the
    middle of a round film is a large part of the rim (distances to the rim vary only
    quadratically around the nearest point); the convexity test cuts that about six-fold
    on the benchmark dome. A small slack (1e-9 relative) keeps rounding on the safe side.

    Parameters
    ----------
    tri : (u, 3, 3) float
      Face corners, mm.
    a, seg_ab : (s, 3) float
      Segment starts and directions (end - start), mm.
    inv_l2 : (s,) float
      ``1 / |ab|²`` (0 for a zero-length segment), mm⁻².

    Returns
    -------
    counts : (u,) int
      Candidates per face (at least one).
    flat : (sum(counts),) int
      Segment indices, face by face.
    """
    u = len(tri)
    centre = tri.mean(axis=1)
    offsets = tri - centre[:, None]  # (u, 3, 3): corner - centroid
    radius = np.linalg.norm(offsets, axis=2).max(axis=1)
    half = float(np.sqrt(1.0 / inv_l2[inv_l2 > 0.0].min())) / 2.0 if (inv_l2 > 0).any() else 0.0
    tree = cKDTree(a + seg_ab / 2.0)
    _, near_ = tree.query(centre, k=1, workers=-1)
    near = np.asarray(near_, dtype=np.int64)
    upper = np.linalg.norm(_segment_offset(centre, a[near], seg_ab[near], inv_l2[near]), axis=1)
    reach = (upper + 2.0 * radius + half) * (1.0 + 1e-9) + 1e-9
    lists = tree.query_ball_point(centre, reach, workers=-1)
    counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=u)
    flat = np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=int(counts.sum()))
    owner = np.repeat(np.arange(u), counts)

    # 2. The band, with exact centroid-to-segment distances.
    gap = _segment_offset(centre[owner], a[flat], seg_ab[flat], inv_l2[flat])  # c - q_s
    dc = np.sqrt(np.einsum("ij,ij->i", gap, gap))
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    e_centre = np.minimum.reduceat(dc, first)
    at_min = np.flatnonzero(dc == e_centre[owner])
    s0 = flat[at_min[np.r_[True, owner[at_min][1:] != owner[at_min][:-1]]]]
    keep = np.flatnonzero(dc <= ((e_centre + 2.0 * radius) * (1.0 + 1e-9) + 1e-9)[owner])
    flat, owner, gap, dc = flat[keep], owner[keep], gap[keep], dc[keep]

    # 3. The convexity test against s0, corner by corner.
    corner_s0 = np.stack(
        [
            np.linalg.norm(_segment_offset(tri[:, k], a[s0], seg_ab[s0], inv_l2[s0]), axis=1)
            for k in range(3)
        ],
        axis=1,
    )  # (u, 3): d(v_k, s0)
    inv_dc = np.divide(1.0, dc, out=np.zeros_like(dc), where=dc > 0.0)
    margin = np.full(len(dc), np.inf)
    for k in range(3):
        tangent = dc + np.einsum("ij,ij->i", gap, offsets[owner, k]) * inv_dc
        np.minimum(margin, tangent - corner_s0[owner, k], out=margin)
    # A segment through the centroid (dc = 0) has no tangent plane there: kept.
    needed = (margin <= 1e-9 * (1.0 + dc)) | (dc <= 0.0)
    flat, owner = flat[needed], owner[needed]
    return np.bincount(owner, minlength=u).astype(np.int64), flat.astype(np.int64)


def _chunks(width_sorted: NDArray[np.int64], budget: int = 262_144) -> list[tuple[int, int]]:
    """Split points sorted by candidate count into ``[lo, hi)`` runs of about
    ``budget`` (point, candidate) pairs each, padded to the run's widest point."""
    n = len(width_sorted)
    runs = []
    lo = 0
    while lo < n:
        # Largest hi with (hi - lo) * width_sorted[hi - 1] <= budget, at least 256 points.
        good, bad = min(lo + 256, n), n + 1
        while bad - good > 1:
            mid = (good + bad) // 2
            if (mid - lo) * int(width_sorted[mid - 1]) <= budget:
                good = mid
            else:
                bad = mid
        runs.append((lo, good))
        lo = good
    return runs


def _distance_by_face(
    p: NDArray[np.float64],
    face_of: NDArray[np.int64],
    counts: NDArray[np.int64],
    start: NDArray[np.int64],
    cand_a: NDArray[np.float64],
    cand_ab: NDArray[np.float64],
    cand_inv_l2: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Exact edge distance of points on known faces, by per-face candidate lists.

    Face ``j``'s candidates are slots ``start[j] : start[j] + counts[j]`` of ``cand_*``
    (segment start, direction, ``1 / |ab|²``). Each point is compared with its face's
    list only, with the same arithmetic as `distance_to_segments`. The kernel works on
    one coordinate plane at a time (contiguous (points, candidates) arrays, no (…, 3)
    temporaries), in chunks of similar width split over two threads.
    """
    # Candidate data laid out slot by slot (one gather per point and plane), plus one
    # padding slot: a zero-length segment far away (finite, so no inf - inf).
    far = 1e30
    slot_a = [np.append(cand_a[:, i], far) for i in range(3)]
    slot_ab = [np.append(cand_ab[:, i], 0.0) for i in range(3)]
    slot_inv = np.append(cand_inv_l2, 0.0)
    pad = len(cand_a)

    out = np.empty(len(p))
    # Points sorted by candidate count, so each chunk pads to nearly its own width.
    width_of = counts[face_of]
    order = np.argsort(width_of, kind="stable")
    width_sorted = width_of[order]

    def run(run_: tuple[int, int]) -> None:
        lo, hi = run_
        chunk = order[lo:hi]
        face = face_of[chunk]
        cols = np.arange(int(width_sorted[hi - 1]))
        pos = np.where(cols < counts[face][:, None], start[face][:, None] + cols, pad)
        rel = [p[chunk, i][:, None] - slot_a[i][pos] for i in range(3)]
        ab = [slot_ab[i][pos] for i in range(3)]
        t = np.clip((rel[0] * ab[0] + rel[1] * ab[1] + rel[2] * ab[2]) * slot_inv[pos], 0.0, 1.0)
        # |rel - t ab|² from the offset itself, not |rel|² - t (2 rel·ab - t |ab|²): that
        # cancels to ~1e-16 mm² for points on the free edge, i.e. a distance of 1e-8 mm.
        d2 = np.zeros(pos.shape)
        for i in range(3):
            r = rel[i] - t * ab[i]
            d2 += r * r
        out[chunk] = np.sqrt(d2.min(axis=1))

    # numpy releases the GIL in the heavy array operations: two threads, two cores.
    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(run, _chunks(width_sorted)))
    return out


def edge_distance_geodesic(
    target: trimesh.Trimesh, points_on_target: ArrayLike, faces: ArrayLike
) -> NDArray[np.float64]:
    """Along-the-surface distance from points on the target to its free edge, mm.

    Multi-source Dijkstra over the edge graph from every boundary vertex, then linear
    interpolation of the vertex distances with the barycentric coordinates of each point
    in its face.

    Parameters
    ----------
    target : trimesh.Trimesh
      Target mesh, mm.
    points_on_target : (n, 3) float
      Points on the target, mm.
    faces : (n,) int
      The face each point lies on.

    Returns
    -------
    distance : (n,) float
      Graph-geodesic distance to the free edge, mm.
    """
    v = np.asanyarray(target.vertices, dtype=np.float64)
    f = np.asanyarray(target.faces, dtype=np.int64)
    boundary = np.unique(boundary_edges(f))
    if len(boundary) == 0:
        raise ValueError("the target has no free edge (it is closed)")
    e = np.unique(np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    graph = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(v), len(v))).tocsr()
    vertex_d = np.asarray(
        dijkstra(graph, directed=False, indices=boundary, min_only=True), dtype=np.float64
    )
    corners = f[np.asanyarray(faces, dtype=np.int64)]
    bary = barycentric(v[corners], np.asanyarray(points_on_target, dtype=np.float64))
    return np.asarray(np.einsum("ij,ij->i", bary, vertex_d[corners]), dtype=np.float64)


def barycentric(triangles: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Barycentric coordinates of points in their triangles, clipped to the triangle.

    Parameters
    ----------
    triangles : (n, 3, 3) float
      Corners A, B, C, mm.
    points : (n, 3) float
      Points (on or near the triangles), mm.

    Returns
    -------
    weights : (n, 3) float
      Non-negative weights of A, B, C summing to 1.
    """
    tri = np.asanyarray(triangles, dtype=np.float64)
    p = np.asanyarray(points, dtype=np.float64)
    ab = tri[:, 1] - tri[:, 0]
    ac = tri[:, 2] - tri[:, 0]
    ap = p - tri[:, 0]
    d00 = np.einsum("ij,ij->i", ab, ab)
    d01 = np.einsum("ij,ij->i", ab, ac)
    d11 = np.einsum("ij,ij->i", ac, ac)
    d20 = np.einsum("ij,ij->i", ap, ab)
    d21 = np.einsum("ij,ij->i", ap, ac)
    det = d00 * d11 - d01 * d01
    safe = np.where(det > 0.0, det, 1.0)
    v = np.where(det > 0.0, (d11 * d20 - d01 * d21) / safe, 0.0)
    w = np.where(det > 0.0, (d00 * d21 - d01 * d20) / safe, 0.0)
    out = np.clip(np.column_stack([1.0 - v - w, v, w]), 0.0, 1.0)
    return np.asarray(out / out.sum(axis=1, keepdims=True), dtype=np.float64)


@dataclass(frozen=True)
class Shell:
    """Deviation statistics of the scan vertices in one edge shell.

    Attributes
    ----------
    from_mm, to_mm : float
      Shell bounds, edge distance in mm: ``from_mm <= d < to_mm``.
    n : int
      Scan vertices in the shell.
    mean_deviation_mm : float or None
      Mean unsigned deviation, mm (None when the shell is empty).
    mean_deviation_pct : float or None
      The same in % of the target's bounding-box diagonal.
    """

    from_mm: float
    to_mm: float
    n: int
    mean_deviation_mm: float | None
    mean_deviation_pct: float | None

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)


def shell_profile(
    edge_distance: ArrayLike,
    deviation: ArrayLike,
    diagonal: float,
    width: float = tol.shell_width,
) -> tuple[Shell, ...]:
    """Mean deviation in shells of edge distance ``[0, w), [w, 2w), …``.

    Parameters
    ----------
    edge_distance : (n,) float
      Distance of each scan vertex's closest target point from the free edge, mm.
    deviation : (n,) float
      Unsigned deviation of each scan vertex, mm.
    diagonal : float
      Target bounding-box diagonal, mm (for the percentages).
    width : float
      Shell width, mm.

    Returns
    -------
    shells : tuple of Shell
      From the rim inwards up to the innermost occupied shell; empty shells in between
      are kept (``n = 0``) so the profile's x axis has no gaps.
    """
    d = np.asanyarray(edge_distance, dtype=np.float64)
    dev = np.asanyarray(deviation, dtype=np.float64)
    if len(d) == 0:
        return ()
    k = np.floor(np.maximum(d, 0.0) / width).astype(np.int64)
    counts = np.bincount(k)
    sums = np.bincount(k, weights=dev)
    shells = []
    for i, (n, s) in enumerate(zip(counts, sums, strict=True)):
        mean = float(s / n) if n else None
        shells.append(
            Shell(
                from_mm=i * width,
                to_mm=(i + 1) * width,
                n=int(n),
                mean_deviation_mm=mean,
                mean_deviation_pct=None if mean is None else 100.0 * mean / diagonal,
            )
        )
    return tuple(shells)
