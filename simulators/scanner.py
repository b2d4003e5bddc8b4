"""A simulated structured-light scanner: what a Revopoint-style scan of a film looks like.

The dry run's scripted technician scans the morphed film with this, and the evaluation
tests use it to make scans with a known answer. It samples a surface mesh the way one
view of a structured-light scanner does:

* **visible side only** — a z-buffer over a regular grid of rays, so a surface hidden
  behind another one along the view (the far side of a closed shape, the lower sheet of
  an overhang) is absent;
* **noise along the view ray** — seeded Gaussian, ~0.05 mm (the depth is what a
  structured-light scanner triangulates, so that is where its error lies);
* **holes at grazing angles** — where the surface normal is more than ``max_angle_deg``
  from the view direction the fringes smear and the scanner returns nothing;
* **a triangulated mesh**, the grid's quads split in two, with no triangle bridging a
  depth jump (an occlusion edge), as scanner software exports it; written as binary STL.

The camera is orthographic: at the working distance of a desktop scanner (~150–400 mm)
the rays across a 60 mm film are parallel to within a few degrees, which changes neither
the sampling density nor the occlusion enough to matter to the evaluation. Projector
shadowing (the triangulation angle) is not modelled; one call is one view, and the scan
is returned in the input mesh's frame (the evaluation registers it anyway).

This is a simulator: runtime code never imports it (an import-linter contract says so).
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from pmt_lab.errors import BadInputError

logger = logging.getLogger(__name__)

#: Grid spacing (distance between neighbouring rays), mm. About 300 k vertices on the
#: paper's ~60 mm dome, like a Revopoint scan of a film after its own decimation.
DEFAULT_SPACING_MM = 0.07
#: One-sigma depth noise along the view ray, mm (structured-light scanners: tens of µm).
DEFAULT_NOISE_MM = 0.05
#: Surfaces tilted further than this from the view return no data, degrees.
DEFAULT_MAX_ANGLE_DEG = 75.0
#: Refuse grids with more rays than this (a spacing typo would exhaust memory).
MAX_RAYS = 40_000_000
#: Triangle–ray candidates processed per chunk of the z-buffer (bounds memory).
CHUNK_CANDIDATES = 4_000_000
#: Text at the start of the binary STL header.
STL_HEADER = b"pmt-lab simulated structured-light scan (binary STL, mm)"


class ScanParameterError(BadInputError, ValueError):
    """A scan was asked for with a malformed mesh or parameter; the message names it."""


def _check_positive(name: str, value: float, upper: float | None = None) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0.0 or (upper is not None and v >= upper):
        allowed = f"0 < {name} < {upper:g}" if upper is not None else f"{name} > 0"
        raise ScanParameterError(f"scanner: {name} = {value!r} is outside {allowed}")
    return v


def _view_basis(view: ArrayLike) -> NDArray[np.float64]:
    """Rows e1, e2, d: an orthonormal frame with d toward the camera and e1 × e2 = d."""
    d = np.asarray(view, dtype=np.float64)
    if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) < 1e-12:
        raise ScanParameterError(
            f"scanner: view must be a finite, non-zero 3-vector (toward the camera), got {view!r}"
        )
    d = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e2 = np.cross(d, helper)
    e2 /= np.linalg.norm(e2)
    e1 = np.cross(e2, d)
    return np.stack([e1, e2, d])


def _check_mesh(
    vertices: ArrayLike, faces: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    v = np.asanyarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise ScanParameterError(f"scanner: vertices must have shape (n >= 3, 3), got {v.shape}")
    if not np.isfinite(v).all():
        bad = int((~np.isfinite(v).all(axis=1)).sum())
        raise ScanParameterError(f"scanner: {bad} vertices have NaN or infinite coordinates")
    f_raw = np.asanyarray(faces)
    if f_raw.ndim != 2 or f_raw.shape[1] != 3 or len(f_raw) == 0:
        raise ScanParameterError(f"scanner: faces must have shape (m >= 1, 3), got {f_raw.shape}")
    if not np.issubdtype(f_raw.dtype, np.integer):
        raise ScanParameterError(f"scanner: faces must be integer indices, got {f_raw.dtype}")
    f = f_raw.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise ScanParameterError(
            f"scanner: face indices must lie in 0..{len(v) - 1}, got {f.min()}..{f.max()}"
        )
    return v, f


def _zbuffer(
    uvw: NDArray[np.float64],
    faces: NDArray[np.int64],
    origin: NDArray[np.float64],
    shape: tuple[int, int],
    spacing: float,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Nearest-to-camera depth and face per grid ray (``-inf`` / ``-1`` where none hits).

    Parameters
    ----------
    uvw : (n, 3) float
      Vertices in the view frame: image-plane ``u, v`` and depth ``w`` (larger is nearer
      the camera), mm.
    faces : (m, 3) int
      Triangles with a non-degenerate projection.
    origin : (2,) float
      ``u, v`` of ray (0, 0), mm.
    shape : (int, int)
      Rays along ``u`` and ``v``.
    spacing : float
      Ray spacing, mm.

    Returns
    -------
    depth : (nu * nv,) float
      Depth of the first surface each ray meets, mm.
    face : (nu * nv,) int
      Index into ``faces`` of that surface.
    """
    nu, nv = shape
    depth = np.full(nu * nv, -np.inf)
    face = np.full(nu * nv, -1, dtype=np.int64)
    tri = uvw[faces]  # (m, 3 corners, 3)
    lo = np.ceil((tri[:, :, :2].min(axis=1) - origin) / spacing - 1e-9).astype(np.int64)
    hi = np.floor((tri[:, :, :2].max(axis=1) - origin) / spacing + 1e-9).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, np.array([nu - 1, nv - 1]))
    span = np.maximum(hi - lo + 1, 0)
    count = span[:, 0] * span[:, 1]
    bounds = np.searchsorted(
        np.cumsum(count), np.arange(CHUNK_CANDIDATES, count.sum() + 1, CHUNK_CANDIDATES)
    )
    starts = np.concatenate([[0], bounds, [len(faces)]])
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        if b <= a:
            continue
        ids = np.arange(a, b)[count[a:b] > 0]
        if len(ids) == 0:
            continue
        c = count[ids]
        which = np.repeat(ids, c)
        local = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        ii = lo[which, 0] + local % span[which, 0]
        jj = lo[which, 1] + local // span[which, 0]
        pu = origin[0] + ii * spacing
        pv = origin[1] + jj * spacing
        t = tri[which]
        ua, va, ub, vb = t[:, 0, 0], t[:, 0, 1], t[:, 1, 0], t[:, 1, 1]
        uc, vc = t[:, 2, 0], t[:, 2, 1]
        den = (vb - vc) * (ua - uc) + (uc - ub) * (va - vc)
        l1 = ((vb - vc) * (pu - uc) + (uc - ub) * (pv - vc)) / den
        l2 = ((vc - va) * (pu - uc) + (ua - uc) * (pv - vc)) / den
        l3 = 1.0 - l1 - l2
        eps = -1e-9
        inside = (l1 >= eps) & (l2 >= eps) & (l3 >= eps)
        if not inside.any():
            continue
        w = l1 * t[:, 0, 2] + l2 * t[:, 1, 2] + l3 * t[:, 2, 2]
        pix = (ii * nv + jj)[inside]
        w = w[inside]
        fw = which[inside]
        order = np.lexsort((-w, pix))
        pix, w, fw = pix[order], w[order], fw[order]
        first = np.ones(len(pix), dtype=bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, w, fw = pix[first], w[first], fw[first]
        nearer = w > depth[pix]
        depth[pix[nearer]] = w[nearer]
        face[pix[nearer]] = fw[nearer]
    return depth, face


def scan_surface(
    vertices: ArrayLike,
    faces: ArrayLike,
    *,
    seed: int,
    view: Sequence[float] = (0.0, 0.0, 1.0),
    spacing_mm: float = DEFAULT_SPACING_MM,
    noise_mm: float = DEFAULT_NOISE_MM,
    max_angle_deg: float = DEFAULT_MAX_ANGLE_DEG,
) -> trimesh.Trimesh:
    """Scan one side of a surface as a structured-light scanner would.

    Parameters
    ----------
    vertices : (n, 3) float
      Surface vertices, mm.
    faces : (m, 3) int
      Triangles (either orientation; a thin film is seen from whichever side faces the
      camera).
    seed : int
      Seed of the depth noise: equal arguments give an identical scan.
    view : (3,) float
      Direction from the object toward the camera (need not be unit length). The
      default looks straight down on a film lying in the x–y plane.
    spacing_mm : float
      Distance between neighbouring rays on the image plane, mm (> 0). The default gives
      a few hundred thousand vertices on a ~60 mm film; use ~0.3–0.5 mm in tests.
    noise_mm : float
      One-sigma Gaussian depth noise along the view ray, mm (>= 0).
    max_angle_deg : float
      Surfaces whose normal is more than this from the view direction (grazing) give no
      data, degrees, in (0, 90).

    Returns
    -------
    scan : trimesh.Trimesh
      The scanned patch in the input's frame, mm: vertices (k, 3) float64, faces (l, 3)
      int64, each face counter-clockwise seen from the camera. ``scan.metadata`` holds
      ``rays`` (grid size), ``hits`` (rays meeting the surface), ``grazing_holes`` (hits
      dropped as grazing), ``isolated`` (samples left without a triangle, dropped),
      ``view`` (unit), ``spacing_mm``, ``noise_mm``, ``max_angle_deg`` and ``seed``.

    Raises
    ------
    ScanParameterError
      Malformed mesh (shape, NaN, indices), zero view vector, spacing, noise or angle out
      of range, a grid of more than `MAX_RAYS` rays, or nothing visible.
    """
    v, f = _check_mesh(vertices, faces)
    spacing = _check_positive("spacing_mm", spacing_mm)
    noise = float(noise_mm)
    if not np.isfinite(noise) or noise < 0.0:
        raise ScanParameterError(f"scanner: noise_mm = {noise_mm!r} is outside noise_mm >= 0")
    max_angle = _check_positive("max_angle_deg", max_angle_deg, upper=90.0)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ScanParameterError(f"scanner: seed must be an integer, got {seed!r}")
    basis = _view_basis(view)
    d = basis[2]

    uvw = v @ basis.T
    normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(normals, axis=1)
    ok = length > 1e-15 * max(1.0, float(np.abs(v).max()) ** 2)
    cosine = np.zeros(len(f))
    cosine[ok] = np.abs(normals[ok] @ d) / length[ok]
    # Edge-on triangles cover no ray but still occlude nothing; drop them from the raster.
    projected = ok & (cosine > 1e-9)
    used = f[projected]
    used_cos = cosine[projected]

    lo = uvw[:, :2].min(axis=0)
    hi = uvw[:, :2].max(axis=0)
    shape_f = np.floor((hi - lo) / spacing) + 1
    rays = float(shape_f[0] * shape_f[1])
    if rays > MAX_RAYS:
        raise ScanParameterError(
            f"scanner: spacing_mm = {spacing:g} over a {hi[0] - lo[0]:.4g} × {hi[1] - lo[1]:.4g}"
            f" mm view needs {rays:.3g} rays, more than {MAX_RAYS:g}; use a coarser spacing"
        )
    nu, nv = int(shape_f[0]), int(shape_f[1])
    depth, face = _zbuffer(uvw, used, lo, (nu, nv), spacing)

    hit = face >= 0
    grazing = hit.copy()
    grazing[hit] = used_cos[face[hit]] < np.cos(np.radians(max_angle))
    valid = hit & ~grazing
    if not valid.any():
        raise ScanParameterError(
            f"scanner: nothing visible from view {tuple(np.round(d, 4))}: "
            f"{int(hit.sum())} rays hit the surface, all at more than {max_angle:g}° (grazing)"
        )
    rng = np.random.default_rng(int(seed))
    index = np.full(nu * nv, -1, dtype=np.int64)
    index[valid] = np.arange(int(valid.sum()))
    flat = np.flatnonzero(valid)
    ii, jj = np.divmod(flat, nv)
    w = depth[flat] + (rng.normal(0.0, noise, len(flat)) if noise > 0.0 else 0.0)
    points = (lo[0] + ii * spacing)[:, None] * basis[0] + (lo[1] + jj * spacing)[:, None] * basis[1]
    points += w[:, None] * d

    grid = index.reshape(nu, nv)
    wflat = np.full(nu * nv, np.nan)
    wflat[flat] = w
    wgrid = wflat.reshape(nu, nv)
    # A legitimate slope up to max_angle changes the depth by spacing·tan(angle) per ray
    # (√2 on the diagonal), plus the noise of two samples; a larger jump is an occlusion
    # edge that the scanner software does not bridge.
    jump = np.sqrt(2.0) * spacing * np.tan(np.radians(max_angle)) + 6.0 * np.sqrt(2.0) * noise
    c00, c10, c01, c11 = grid[:-1, :-1], grid[1:, :-1], grid[:-1, 1:], grid[1:, 1:]
    w00, w10, w01, w11 = wgrid[:-1, :-1], wgrid[1:, :-1], wgrid[:-1, 1:], wgrid[1:, 1:]
    tris = []
    for (a, b, c), (wa, wb, wc) in (
        ((c00, c10, c11), (w00, w10, w11)),
        ((c00, c11, c01), (w00, w11, w01)),
    ):
        with np.errstate(invalid="ignore"):
            spread = np.maximum(np.maximum(wa, wb), wc) - np.minimum(np.minimum(wa, wb), wc)
            keep = (a >= 0) & (b >= 0) & (c >= 0) & (spread <= jump)
        tris.append(np.stack([a[keep], b[keep], c[keep]], axis=1))
    tri = np.concatenate(tris)
    if len(tri) == 0:
        raise ScanParameterError(
            f"scanner: spacing_mm = {spacing:g} is too coarse for this surface: no two "
            "neighbouring rays hit it"
        )
    referenced = np.zeros(len(points), dtype=bool)
    referenced[tri.ravel()] = True
    remap = np.cumsum(referenced) - 1
    out = trimesh.Trimesh(points[referenced], remap[tri], process=False, validate=False)
    out.metadata.update(
        rays=nu * nv,
        hits=int(hit.sum()),
        grazing_holes=int(grazing.sum()),
        isolated=int((~referenced).sum()),
        view=[float(x) for x in d],
        spacing_mm=spacing,
        noise_mm=noise,
        max_angle_deg=max_angle,
        seed=int(seed),
    )
    logger.info(
        "simulated scan: %d vertices, %d faces (%d rays, %d hits, %d grazing holes)",
        len(out.vertices),
        len(out.faces),
        nu * nv,
        int(hit.sum()),
        int(grazing.sum()),
    )
    return out


def write_stl(mesh: trimesh.Trimesh, path: str | Path) -> Path:
    """Write a mesh as binary STL, as scanner software exports it.

    Little-endian: an 80-byte header, a uint32 face count, then per face the unit normal
    and three corners as float32 (mm) and a zero uint16 attribute. Written to a temporary
    file beside ``path`` and renamed, so a reader never sees half a scan.

    Parameters
    ----------
    mesh : trimesh.Trimesh
      Triangles to write, mm.
    path : str or Path
      Destination ``.stl`` file; its folder must exist.

    Returns
    -------
    path : Path
      The file written.

    Raises
    ------
    ScanParameterError
      A mesh without faces.
    """
    p = Path(path)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1:] != (3,) or len(f) == 0:
        raise ScanParameterError(f"scanner: cannot write {p}: the mesh has no triangles")
    corners = v[f]
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    record = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
    data = np.zeros(len(f), dtype=record)
    data["normal"] = n
    data["corners"] = corners
    header = STL_HEADER.ljust(80, b" ")[:80]
    fd, tmp = tempfile.mkstemp(prefix=p.name + ".", suffix=".part", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(header)
            fh.write(np.uint32(len(f)).tobytes())
            fh.write(data.tobytes())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    logger.info("wrote %s: %d faces", p, len(f))
    return p
