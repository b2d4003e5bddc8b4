"""
visible.py
----------

The side of a dried film a scanner above it sees: a depth buffer over a regular grid of
parallel rays along the film's mean normal (the scanner looks down at the film lying on
the bench). A triangle is visible when it is the first surface some ray meets, or when
its centroid lies within a small depth tolerance of the buffer (thin rod strips that no
ray centre falls in). The tucks folded under the surface are hidden; this is what the
predicted deviation and the inverse design's objective score, as a scan would.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pmt_lab.morph.mesh import FloatArray, IntArray

logger = logging.getLogger(__name__)

#: Rays per mean triangle edge along each image axis.
RAYS_PER_EDGE = 3.0
#: Most rays of one buffer (a 60 mm film at 0.1 mm spacing is 0.36 M).
MAX_RAYS = 4_000_000
#: Candidate (triangle, ray) pairs per chunk.
CHUNK = 400_000


def view_direction(vertices: FloatArray, faces: IntArray) -> FloatArray:
    """Unit area-weighted mean normal of the film, oriented toward +z, shape (3,)."""
    p = vertices[faces]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]).sum(axis=0)
    norm = float(np.linalg.norm(n))
    if norm == 0.0:
        return np.array([0.0, 0.0, 1.0])
    n = n / norm
    return np.asarray(n if n[2] >= 0 else -n)


def _basis(view: FloatArray) -> FloatArray:
    helper = np.array([1.0, 0.0, 0.0]) if abs(view[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(helper, view)
    u /= np.linalg.norm(u)
    v = np.cross(view, u)
    return np.stack([u, v, view])


@dataclass
class DepthBuffer:
    """First surface along each ray of a grid (``owner`` −1 where no surface is).

    Attributes
    ----------
    depth : (nu * nv,) float
        Height of the first hit along the view direction, mm (−inf: none).
    owner : (nu * nv,) int
        Triangle hit first.
    basis : (3, 3) float
        Rows ``u, v, view``.
    origin : (2,) float
        ``u, v`` of ray (0, 0), mm.
    shape
        Rays along ``u`` and ``v``.
    step
        Ray spacing, mm.
    """

    depth: FloatArray
    owner: IntArray
    basis: FloatArray
    origin: FloatArray
    shape: tuple[int, int]
    step: float

    def points(self) -> FloatArray:
        """The hit points (k, 3), mm, in the film's frame (row-major over the grid)."""
        nu, nv = self.shape
        hit = np.flatnonzero(self.owner >= 0)
        i, j = hit // nv, hit % nv
        uvw = np.column_stack(
            [self.origin[0] + i * self.step, self.origin[1] + j * self.step, self.depth[hit]]
        )
        return np.asarray(uvw @ self.basis)

    def range_mesh(self, max_jump: float) -> tuple[FloatArray, IntArray]:
        """The hits as a range-image mesh, as a scanner returns one: neighbouring hits
        joined into triangles unless their depths jump by more than ``max_jump`` mm."""
        nu, nv = self.shape
        index = np.full(nu * nv, -1, dtype=np.int64)
        hit = np.flatnonzero(self.owner >= 0)
        index[hit] = np.arange(len(hit))
        grid = index.reshape(nu, nv)
        depth = self.depth.reshape(nu, nv)
        a, b = grid[:-1, :-1], grid[1:, :-1]
        c, d = grid[:-1, 1:], grid[1:, 1:]
        za, zb, zc, zd = depth[:-1, :-1], depth[1:, :-1], depth[:-1, 1:], depth[1:, 1:]
        tris = []
        for (p, zp), (q, zq), (r, zr) in (((a, za), (b, zb), (d, zd)), ((a, za), (d, zd), (c, zc))):
            ok = (p >= 0) & (q >= 0) & (r >= 0)
            with np.errstate(invalid="ignore"):
                ok &= (np.abs(zp - zq) <= max_jump) & (np.abs(zq - zr) <= max_jump)
                ok &= np.abs(zp - zr) <= max_jump
            tris.append(np.column_stack([p[ok], q[ok], r[ok]]))
        return self.points(), np.vstack(tris).astype(np.int64)


def depth_buffer(
    vertices: FloatArray,
    faces: IntArray,
    view: FloatArray | None = None,
    spacing: float | None = None,
) -> DepthBuffer:
    """Cast the grid of rays along ``−view`` (default :func:`view_direction`); the
    spacing defaults to the mean edge over :data:`RAYS_PER_EDGE`."""
    x = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    d = view_direction(x, f) if view is None else np.asarray(view, float) / np.linalg.norm(view)
    basis = _basis(d)
    uvw = x @ basis.T
    tri = uvw[f]
    edge = float(np.mean(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)))
    step = spacing if spacing is not None else edge / RAYS_PER_EDGE
    depth, owner, lo_uv, shape, step = _cast(uvw, f, step)
    return DepthBuffer(depth, owner, basis, lo_uv, shape, step)


def visible_area(vertices: FloatArray, faces: IntArray, buffer: DepthBuffer) -> FloatArray:
    """Projected area of each triangle a scanner sees (its rays × spacing²), mm², (m,)."""
    owned = buffer.owner[buffer.owner >= 0]
    count = np.bincount(owned, minlength=len(faces)).astype(np.float64)
    return np.asarray(count * buffer.step**2)


def _cast(
    uvw: FloatArray, f: IntArray, step: float
) -> tuple[FloatArray, IntArray, FloatArray, tuple[int, int], float]:
    tri = uvw[f]
    lo_uv = uvw[:, :2].min(axis=0)
    shape = np.floor((uvw[:, :2].max(axis=0) - lo_uv) / step).astype(np.int64) + 1
    while int(shape[0]) * int(shape[1]) > MAX_RAYS:
        step *= 1.5
        shape = np.floor((uvw[:, :2].max(axis=0) - lo_uv) / step).astype(np.int64) + 1
    nu, nv = int(shape[0]), int(shape[1])
    depth = np.full(nu * nv, -np.inf)
    owner = np.full(nu * nv, -1, dtype=np.int64)
    lo = np.ceil((tri[:, :, :2].min(axis=1) - lo_uv) / step - 1e-9).astype(np.int64)
    hi = np.floor((tri[:, :, :2].max(axis=1) - lo_uv) / step + 1e-9).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, np.array([nu - 1, nv - 1]))
    span = np.maximum(hi - lo + 1, 0)
    count = span[:, 0] * span[:, 1]
    cuts = np.searchsorted(np.cumsum(count), np.arange(CHUNK, int(count.sum()) + 1, CHUNK))
    starts = np.concatenate([[0], cuts, [len(f)]])
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        ids = np.arange(a, b)[count[a:b] > 0]
        if len(ids) == 0:
            continue
        c = count[ids]
        which = np.repeat(ids, c)
        local = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        ii = lo[which, 0] + local % span[which, 0]
        jj = lo[which, 1] + local // span[which, 0]
        pu = lo_uv[0] + ii * step
        pv = lo_uv[1] + jj * step
        t = tri[which]
        den = (t[:, 1, 1] - t[:, 2, 1]) * (t[:, 0, 0] - t[:, 2, 0]) + (t[:, 2, 0] - t[:, 1, 0]) * (
            t[:, 0, 1] - t[:, 2, 1]
        )
        ok = np.abs(den) > 1e-300
        den = np.where(ok, den, 1.0)
        l1 = (
            (t[:, 1, 1] - t[:, 2, 1]) * (pu - t[:, 2, 0])
            + (t[:, 2, 0] - t[:, 1, 0]) * (pv - t[:, 2, 1])
        ) / den
        l2 = (
            (t[:, 2, 1] - t[:, 0, 1]) * (pu - t[:, 2, 0])
            + (t[:, 0, 0] - t[:, 2, 0]) * (pv - t[:, 2, 1])
        ) / den
        l3 = 1.0 - l1 - l2
        inside = ok & (l1 >= -1e-9) & (l2 >= -1e-9) & (l3 >= -1e-9)
        if not inside.any():
            continue
        w = (l1 * t[:, 0, 2] + l2 * t[:, 1, 2] + l3 * t[:, 2, 2])[inside]
        pix = (ii * nv + jj)[inside]
        fw = which[inside]
        order = np.lexsort((-w, pix))
        pix, w, fw = pix[order], w[order], fw[order]
        first = np.ones(len(pix), dtype=bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, w, fw = pix[first], w[first], fw[first]
        nearer = w > depth[pix]
        depth[pix[nearer]] = w[nearer]
        owner[pix[nearer]] = fw[nearer]
    return depth, owner, lo_uv, (nu, nv), step


def visible_faces(
    vertices: FloatArray,
    faces: IntArray,
    view: FloatArray | None = None,
    spacing: float | None = None,
    tolerance: float | None = None,
    buffer: DepthBuffer | None = None,
) -> NDArray[np.bool_]:
    """Triangles a scanner looking along ``−view`` sees at all, shape (m,): the first
    surface of some ray, or with its centroid within ``tolerance`` (mm, default a fifth
    of the mean edge) of the buffer. A near-vertical tuck wall can own a few rays at
    a surface polygon's edge: weigh by :func:`visible_area`, not by this flag.

    Parameters
    ----------
    vertices : (n, 3) float
        Dried shape, mm.
    faces : (m, 3) int
    view : (3,) float, optional
        Direction toward the scanner (default: :func:`view_direction`).
    spacing
        Ray spacing, mm (default: the mean edge over :data:`RAYS_PER_EDGE`).
    tolerance
        Depth tolerance of the centroid test, mm.
    buffer
        A buffer already cast for these positions (else one is cast).
    """
    x = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    buf = buffer if buffer is not None else depth_buffer(x, f, view, spacing)
    uvw = x @ buf.basis.T
    tri = uvw[f]
    edge = float(np.mean(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)))
    tol = tolerance if tolerance is not None else 0.2 * edge
    nu, nv = buf.shape
    seen = np.zeros(len(f), dtype=bool)
    seen[buf.owner[buf.owner >= 0]] = True
    # centroids within the tolerance of the buffer at their ray (thin strips)
    cen = tri.mean(axis=1)
    ci = np.clip(np.rint((cen[:, 0] - buf.origin[0]) / buf.step).astype(np.int64), 0, nu - 1)
    cj = np.clip(np.rint((cen[:, 1] - buf.origin[1]) / buf.step).astype(np.int64), 0, nv - 1)
    level = buf.depth[ci * nv + cj]
    seen |= np.isfinite(level) & (cen[:, 2] >= level - tol)
    logger.debug("visible side: %d of %d triangles (%d × %d rays)", int(seen.sum()), len(f), nu, nv)
    return seen


def visible_submesh(
    vertices: FloatArray, faces: IntArray, visible: NDArray[np.bool_]
) -> tuple[FloatArray, IntArray, IntArray]:
    """The visible triangles as their own mesh: vertices (k, 3), faces (v, 3) and the
    original index of each kept vertex (k,)."""
    kept = faces[visible]
    used, inverse = np.unique(kept, return_inverse=True)
    return np.asarray(vertices[used]), inverse.reshape(-1, 3).astype(np.int64), used
