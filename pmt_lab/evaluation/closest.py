"""
closest.py
----------
Exact closest points on a triangle mesh for many query points.

The deviation the paper reports is the distance from each scan vertex to the closest point
of the target *surface*, so this module computes true point-to-triangle distances, never
the distance to the nearest vertex or sample. Candidate triangles come from a KD-tree over
face centroids; each answer carries a certificate: a triangle that was not examined lies at
least ``|p - c_k| - R`` away (``c_k`` the farthest examined centroid, ``R`` the largest
centroid-to-corner radius of any face), so when the best examined distance is below that
bound the answer is exact. Points without a certificate are retried with more candidates
and finally with a ball search that is complete by construction.

This module never loads files, prints or plots; it takes arrays and returns arrays.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cache
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

logger = logging.getLogger(__name__)

#: Points per vectorised block: large enough to amortise numpy overhead, small enough
#: that the (block, k, 3) temporaries stay in cache-friendly sizes.
_BLOCK = 16384
#: Candidate counts tried in turn for points whose answer is not yet certified.
_ROUNDS = (12, 64, 256)
#: Queries of at least this many points are answered in Z-order (see `spatial_order`).
_SORT_MIN = 65536

Backend = Literal["auto", "numpy", "igl"]


@cache
def igl_available() -> bool:
    """Whether the optional compiled backend (libigl) can be imported."""
    try:
        import igl  # noqa: F401
    except ImportError:
        return False
    return True


def closest_point_on_triangles(
    points: ArrayLike, triangles: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closest point on each triangle to the matching point (Ericson's region test).

    Parameters
    ----------
    points : (n, 3) float
      Query points, mm.
    triangles : (n, 3, 3) float
      One triangle per point, corners A, B, C along axis 1, mm.

    Returns
    -------
    closest : (n, 3) float
      Closest point of triangle ``i`` to point ``i``, mm.
    distance_sq : (n,) float
      Squared distance between them, mm².
    """
    p = np.asanyarray(points, dtype=np.float64)
    tri = np.asanyarray(triangles, dtype=np.float64)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab = b - a
    ac = c - a
    ap = p - a
    bp = p - b
    cp = p - c

    def dot(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(np.einsum("ij,ij->i", u, v), dtype=np.float64)

    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    # Barycentric weights (v on AB, w on AC) for the interior, then each Voronoi region
    # overrides them in reverse priority so the first matching region of the
    # if-chain wins, exactly as in the scalar algorithm.
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0.0, vb / denom, 0.0)
        w = np.where(denom != 0.0, vc / denom, 0.0)

        e_bc = (d4 - d3) + (d5 - d6)
        t_bc = np.where(e_bc != 0.0, (d4 - d3) / e_bc, 0.0)
        m = (va <= 0.0) & (d4 - d3 >= 0.0) & (d5 - d6 >= 0.0)
        v = np.where(m, 1.0 - t_bc, v)
        w = np.where(m, t_bc, w)

        e_ac = d2 - d6
        t_ac = np.where(e_ac != 0.0, d2 / e_ac, 0.0)
        m = (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0)
        v = np.where(m, 0.0, v)
        w = np.where(m, t_ac, w)

        m = (d6 >= 0.0) & (d5 <= d6)
        v = np.where(m, 0.0, v)
        w = np.where(m, 1.0, w)

        e_ab = d1 - d3
        t_ab = np.where(e_ab != 0.0, d1 / e_ab, 0.0)
        m = (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0)
        v = np.where(m, t_ab, v)
        w = np.where(m, 0.0, w)

        m = (d3 >= 0.0) & (d4 <= d3)
        v = np.where(m, 1.0, v)
        w = np.where(m, 0.0, w)

        m = (d1 <= 0.0) & (d2 <= 0.0)
        v = np.where(m, 0.0, v)
        w = np.where(m, 0.0, w)

    closest = a + ab * v[:, None] + ac * w[:, None]
    diff = p - closest
    return closest, dot(diff, diff)


@dataclass(frozen=True)
class ClosestPoints:
    """Answer of a closest-point query.

    Attributes
    ----------
    points : (n, 3) float
      Closest point on the mesh for each query, mm.
    distance : (n,) float
      Unsigned distance from each query to its closest point, mm.
    face : (n,) int
      Index of the face the closest point lies on.
    exact : (n,) bool
      True where the answer is certified to be the true closest point.
    """

    points: NDArray[np.float64]
    distance: NDArray[np.float64]
    face: NDArray[np.int64]
    exact: NDArray[np.bool_]


class TriangleIndex:
    """A triangle mesh prepared for exact closest-point queries.

    Parameters
    ----------
    vertices : (v, 3) float
      Mesh vertices, mm.
    faces : (m, 3) int
      Triangles as vertex indices. Degenerate (zero-area) faces are allowed but make the
      certificate looser; the importer drops them.
    workers : int
      Threads for the KD-tree queries and the vectorised blocks (numpy releases the GIL
      in the heavy array operations). ``-1`` uses every core.
    backend : {"auto", "numpy", "igl"}
      ``"numpy"`` is the certified KD-tree search above (numpy + scipy only). ``"igl"``
      uses libigl's AABB tree (compiled, float64, exact; the optional ``fast`` extra).
      ``"auto"`` picks libigl when it is installed.
    """

    def __init__(
        self,
        vertices: ArrayLike,
        faces: ArrayLike,
        workers: int = -1,
        backend: Backend = "auto",
    ) -> None:
        v = np.asanyarray(vertices, dtype=np.float64)
        f = np.asanyarray(faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError("vertices must be (v, 3) and faces (m, 3)")
        if len(f) == 0:
            raise ValueError("a mesh with no faces has no closest point")
        if backend not in ("auto", "numpy", "igl"):
            raise ValueError(f"backend must be 'auto', 'numpy' or 'igl', got {backend!r}")
        if backend == "auto":
            backend = "igl" if igl_available() else "numpy"
        self.backend: Backend = backend
        self._vertices = np.ascontiguousarray(v)
        self._faces = np.ascontiguousarray(f)
        self._aabb: Any = None
        if backend == "igl":
            import igl

            self._aabb = igl.AABB()
            self._aabb.init(self._vertices, self._faces)
        self.triangles: NDArray[np.float64] = np.ascontiguousarray(v[f])
        self.centroids: NDArray[np.float64] = self.triangles.mean(axis=1)
        #: (m,) largest distance from a face's centroid to its corners, mm.
        self.radius: NDArray[np.float64] = np.linalg.norm(
            self.triangles - self.centroids[:, None, :], axis=2
        ).max(axis=1)
        self.radius_max = float(self.radius.max())
        normals = np.cross(
            self.triangles[:, 1] - self.triangles[:, 0],
            self.triangles[:, 2] - self.triangles[:, 0],
        )
        length = np.linalg.norm(normals, axis=1)
        #: (m, 3) unit face normals (zero for degenerate faces).
        self.normals: NDArray[np.float64] = np.divide(
            normals, length[:, None], out=np.zeros_like(normals), where=length[:, None] > 0
        )
        a = self.triangles[:, 0]
        ab = self.triangles[:, 1] - a
        ac = self.triangles[:, 2] - a
        ab2 = np.einsum("ij,ij->i", ab, ab)
        ac2 = np.einsum("ij,ij->i", ac, ac)
        abac = np.einsum("ij,ij->i", ab, ac)
        bc2 = ab2 + ac2 - 2.0 * abac
        det = ab2 * ac2 - abac * abac
        # Degenerate faces get an inverse Gram of zero: their "plane" test then says
        # inside only at A, and the edge distances (always valid) decide.
        good = (det > 0.0) & (ab2 > 0.0) & (ac2 > 0.0) & (bc2 > 0.0)
        inv = np.divide(1.0, det, out=np.zeros_like(det), where=good)
        self._geometry = np.ascontiguousarray(np.hstack([a, ab, ac]))
        self._scalars = np.ascontiguousarray(
            np.column_stack(
                [
                    np.where(ab2 > 0, ab2, 1.0),
                    np.where(ac2 > 0, ac2, 1.0),
                    abac,
                    np.where(bc2 > 0, bc2, 1.0),
                    ac2 * inv,
                    -abac * inv,
                    ab2 * inv,
                ]
            )
        )
        self.tree = cKDTree(self.centroids)
        self.workers = workers

    @property
    def face_count(self) -> int:
        """Number of faces in the index."""
        return len(self.triangles)

    def lower_bound(self, points: ArrayLike) -> NDArray[np.float64]:
        """A cheap lower bound of each point's distance to the mesh, mm.

        ``|p - c_1| - R``: no face is closer than its centroid minus its radius.

        Parameters
        ----------
        points : (n, 3) float
          Query points, mm.

        Returns
        -------
        bound : (n,) float
          Lower bound of the point-to-surface distance, mm (never negative).
        """
        p = np.asanyarray(points, dtype=np.float64)
        d, _ = self.tree.query(p, k=1, workers=self.workers)
        return np.maximum(np.asarray(d, dtype=np.float64) - self.radius_max, 0.0)

    def query(self, points: ArrayLike, exact: bool = True) -> ClosestPoints:
        """Closest point on the mesh for every query point.

        Parameters
        ----------
        points : (n, 3) float
          Query points, mm.
        exact : bool
          If True (default) every answer is certified exact (see the module docstring).
          If False only the first candidate round runs: answers are true surface points
          and an upper bound of the distance, exact where ``exact`` says so. ICP uses
          this for its early, far-from-converged iterations.

        Returns
        -------
        result : ClosestPoints
          Closest points, distances, faces and certificates, all (n, ...).
        """
        p = np.ascontiguousarray(np.asanyarray(points, dtype=np.float64))
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must be (n, 3), got {p.shape}")
        if len(p) < _SORT_MIN:
            return self._query(p, exact)
        # Neighbouring queries walk the same tree nodes and faces: in Z-order they hit
        # the cache (libigl: 12 % faster on a scan's own vertex order, twice as fast on
        # a shuffled one). Each answer is independent of the order, so nothing changes.
        order = spatial_order(p)
        found = self._query(np.ascontiguousarray(p[order]), exact)
        out = ClosestPoints(
            np.empty_like(found.points),
            np.empty_like(found.distance),
            np.empty_like(found.face),
            np.empty_like(found.exact),
        )
        out.points[order] = found.points
        out.distance[order] = found.distance
        out.face[order] = found.face
        out.exact[order] = found.exact
        return out

    def _query(self, p: NDArray[np.float64], exact: bool) -> ClosestPoints:
        """`query` on a contiguous (n, 3) array, in the given order."""
        n = len(p)
        if self._aabb is not None:
            sq, fi, cp = self._aabb.squared_distance(self._vertices, self._faces, p)
            return ClosestPoints(
                np.asarray(cp, dtype=np.float64).reshape(n, 3),
                np.sqrt(np.maximum(np.asarray(sq, dtype=np.float64), 0.0)),
                np.asarray(fi, dtype=np.int64),
                np.ones(n, dtype=bool),
            )
        closest = np.zeros((n, 3))
        dist_sq = np.zeros(n)
        face = np.zeros(n, dtype=np.int64)
        ok = np.zeros(n, dtype=bool)
        blocks = [slice(i, min(i + _BLOCK, n)) for i in range(0, n, _BLOCK)]

        def run(block: slice) -> None:
            c, d, f, e = self._query_block(p[block], exact)
            closest[block], dist_sq[block], face[block], ok[block] = c, d, f, e

        threads = self.workers if self.workers > 0 else (_cpu_count() or 1)
        if threads > 1 and len(blocks) > 1:
            with ThreadPoolExecutor(max_workers=threads) as pool:
                list(pool.map(run, blocks))
        else:
            for block in blocks:
                run(block)
        return ClosestPoints(closest, np.sqrt(dist_sq), face, ok)

    def _candidates(
        self, p: NDArray[np.float64], k: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]]:
        """Best of the ``k`` nearest-centroid faces, with its certificate."""
        m = self.face_count
        k = min(k, m)
        n = len(p)
        dc, idx = self.tree.query(p, k=k, workers=1)
        dc = np.asarray(dc, dtype=np.float64).reshape(n, k)
        idx = np.asarray(idx, dtype=np.int64).reshape(n, k)
        d = self._distance_sq(p, idx)
        best = np.argmin(d, axis=1)
        rows = np.arange(n)
        best_face = idx[rows, best]
        best_c, best_d = closest_point_on_triangles(p, self.triangles[best_face])
        if k == m:
            certified = np.ones(n, dtype=bool)
        else:
            bound = dc[:, -1] - self.radius_max
            certified = (bound > 0.0) & (best_d <= bound * bound)
        return best_c, best_d, best_face, certified

    def _distance_sq(self, p: NDArray[np.float64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
        """Squared distance from point ``i`` to each face ``idx[i, j]``, mm², shape (n, k).

        Only three dot products per pair are formed; the rest uses per-face constants.
        Inside the triangle's prism the distance is to the plane, otherwise to the
        nearest of the three edges (the triangle is convex).
        """
        geo = self._geometry[idx]  # (n, k, 9): a, ab, ac
        s = self._scalars[idx]  # (n, k, 6)
        ap = p[:, None, :] - geo[..., 0:3]
        pp = np.einsum("ijk,ijk->ij", ap, ap)
        d1 = np.einsum("ijk,ijk->ij", ap, geo[..., 3:6])
        d2 = np.einsum("ijk,ijk->ij", ap, geo[..., 6:9])
        ab2, ac2, abac, bc2 = s[..., 0], s[..., 1], s[..., 2], s[..., 3]
        g00, g01, g11 = s[..., 4], s[..., 5], s[..., 6]
        # Plane projection in barycentric coordinates (inverse Gram matrix per face).
        u = g00 * d1 + g01 * d2
        v = g01 * d1 + g11 * d2
        plane = pp - (u * d1 + v * d2)
        inside = (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0)
        # Edges AB and AC from A, edge BC from B (bp = ap - ab).
        t = np.clip(d1 / ab2, 0.0, 1.0)
        best = pp - t * (2.0 * d1 - t * ab2)
        t = np.clip(d2 / ac2, 0.0, 1.0)
        np.minimum(best, pp - t * (2.0 * d2 - t * ac2), out=best)
        bpbp = pp - 2.0 * d1 + ab2
        e_bp = (d2 - d1) - (abac - ab2)
        t = np.clip(e_bp / bc2, 0.0, 1.0)
        np.minimum(best, bpbp - t * (2.0 * e_bp - t * bc2), out=best)
        out = np.where(inside, plane, best)
        return np.asarray(np.maximum(out, 0.0), dtype=np.float64)

    def _query_block(
        self, p: NDArray[np.float64], exact: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]]:
        c, d, f, ok = self._candidates(p, _ROUNDS[0])
        if not exact:
            return c, d, f, ok
        for k in _ROUNDS[1:]:
            todo = np.flatnonzero(~ok)
            if len(todo) == 0:
                return c, d, f, ok
            c2, d2, f2, ok2 = self._candidates(p[todo], k)
            c[todo], d[todo], f[todo], ok[todo] = c2, d2, f2, ok2
        todo = np.flatnonzero(~ok)
        if len(todo):
            c2, d2, f2 = self._ball(p[todo], np.sqrt(d[todo]))
            c[todo], d[todo], f[todo] = c2, d2, f2
            ok[todo] = True
        return c, d, f, ok

    def _ball(
        self, p: NDArray[np.float64], upper: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """Complete search: every face whose centroid is within ``upper + R``.

        A face closer than ``upper`` has its centroid within ``upper + R`` of the point,
        so the search cannot miss it.
        """
        radius = upper * (1.0 + 1e-9) + self.radius_max * (1.0 + 1e-9) + 1e-12
        lists = self.tree.query_ball_point(p, radius, workers=1)
        counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(p))
        flat = np.fromiter((i for x in lists for i in x), dtype=np.int64, count=int(counts.sum()))
        owner = np.repeat(np.arange(len(p)), counts)
        c, d = closest_point_on_triangles(p[owner], self.triangles[flat])
        # Per-point argmin over a ragged list: sort by (owner, distance), take firsts.
        order = np.lexsort((d, owner))
        first = order[np.r_[0, np.cumsum(counts)[:-1]]]
        return c[first], d[first], flat[first]


def spatial_order(points: ArrayLike) -> NDArray[np.int64]:
    """A permutation that lists points in Z-order (Morton order) of a 1024³ grid.

    Points close in space end up close in the list, so a tree search over them in
    that order reuses what the previous query brought into the cache.

    Parameters
    ----------
    points : (n, 3) float
      Points, any unit.

    Returns
    -------
    order : (n,) int
      Indices into ``points`` (deterministic for equal input).
    """
    p = np.asanyarray(points, dtype=np.float64)
    low = p.min(axis=0)
    span = float((p.max(axis=0) - low).max())
    scale = 1023.0 / span if span > 0.0 else 0.0
    key = np.zeros(len(p), dtype=np.uint32)
    for axis in range(3):
        # 10 bits of the cell index, spread to every third of 30 bits.
        x = np.minimum((p[:, axis] - low[axis]) * scale, 1023.0).astype(np.uint32)
        x = (x | (x << 16)) & 0x030000FF
        x = (x | (x << 8)) & 0x0300F00F
        x = (x | (x << 4)) & 0x030C30C3
        x = (x | (x << 2)) & 0x09249249
        key |= x << axis
    return np.argsort(key).astype(np.int64)


def _cpu_count() -> int | None:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def closest_points(
    points: ArrayLike, vertices: ArrayLike, faces: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Exact closest points on a mesh (one-shot convenience over `TriangleIndex`).

    Parameters
    ----------
    points : (n, 3) float
      Query points, mm.
    vertices : (v, 3) float
      Mesh vertices, mm.
    faces : (m, 3) int
      Mesh triangles.

    Returns
    -------
    closest : (n, 3) float
      Closest surface point, mm.
    distance : (n,) float
      Unsigned distance, mm.
    face : (n,) int
      Face holding the closest point.
    """
    result = TriangleIndex(vertices, faces, backend="numpy").query(points)
    return result.points, result.distance, result.face
