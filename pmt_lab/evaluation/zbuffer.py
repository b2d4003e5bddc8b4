"""
zbuffer.py
----------
A compiled z-buffer for the deviation maps: triangles already projected to pixel
coordinates are drawn once each into a depth buffer, keeping per pixel the value and the
shade of the nearest triangle covering its centre.

A scan of a million vertices has about two million triangles, most of them smaller than
a pixel: the loop visits each one and the few pixel centres inside its bounding box,
which is linear in the triangle count and needs no per-face sample arrays. Coverage is
decided by edge functions that depend only on an edge's two end points, so two triangles
sharing an edge never both miss a pixel centre on it (no cracks in a connected mesh).
This module only draws; colours, views and figures are :mod:`pmt_lab.evaluation.maps`'.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import NDArray

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_F = TypeVar("_F", bound=Callable[..., Any])


def _compiled(func: _F) -> _F:
    """``numba.njit`` with numba's on-disk cache, releasing the GIL, typed for mypy."""
    return cast(_F, numba.njit(cache=True, nogil=True, error_model="numpy")(func))


@_compiled
def _vertex_shades(cam: FloatArray, faces: IntArray) -> FloatArray:
    """Per vertex, the mean shade of the triangles around it (1.0 where there are none)."""
    total = np.zeros(cam.shape[0])
    count = np.zeros(cam.shape[0])
    for t in range(faces.shape[0]):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        ux, uy, uz = cam[b, 0] - cam[a, 0], cam[b, 1] - cam[a, 1], cam[b, 2] - cam[a, 2]
        vx, vy, vz = cam[c, 0] - cam[a, 0], cam[c, 1] - cam[a, 1], cam[c, 2] - cam[a, 2]
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        shade = 0.55 + 0.45 * (abs(nz) / length if length > 0.0 else 0.0)
        for v in (a, b, c):
            total[v] += shade
            count[v] += 1.0
    out = np.ones(cam.shape[0])
    for v in range(cam.shape[0]):
        if count[v] > 0.0:
            out[v] = total[v] / count[v]
    return out


@_compiled
def _draw(
    cam: FloatArray,
    values: FloatArray,
    shades: FloatArray,
    faces: IntArray,
    scale: float,
    size: int,
    depth: FloatArray,
    value: FloatArray,
    shade: FloatArray,
) -> None:
    half = size / 2.0
    for t in range(faces.shape[0]):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        # Pixel coordinates: column to the right, row downwards.
        xa, ya = cam[a, 0] * scale + half, half - cam[a, 1] * scale
        xb, yb = cam[b, 0] * scale + half, half - cam[b, 1] * scale
        xc, yc = cam[c, 0] * scale + half, half - cam[c, 1] * scale
        twice_area = (xb - xa) * (yc - ya) - (xc - xa) * (yb - ya)
        if twice_area == 0.0 or not np.isfinite(twice_area):
            continue  # seen edge-on: covers no pixel centre
        c0 = max(int(np.ceil(min(xa, xb, xc) - 0.5)), 0)
        c1 = min(int(np.floor(max(xa, xb, xc) - 0.5)), size - 1)
        r0 = max(int(np.ceil(min(ya, yb, yc) - 0.5)), 0)
        r1 = min(int(np.floor(max(ya, yb, yc) - 0.5)), size - 1)
        if c0 > c1 or r0 > r1:
            continue
        za, zb, zc = cam[a, 2], cam[b, 2], cam[c, 2]
        inv = 1.0 / twice_area
        for r in range(r0, r1 + 1):
            y = r + 0.5
            for col in range(c0, c1 + 1):
                x = col + 0.5
                # Edge functions, each from its edge's end points only (see the module note).
                wa = ((xb - x) * (yc - y) - (xc - x) * (yb - y)) * inv
                wb = ((xc - x) * (ya - y) - (xa - x) * (yc - y)) * inv
                wc = ((xa - x) * (yb - y) - (xb - x) * (ya - y)) * inv
                if wa < 0.0 or wb < 0.0 or wc < 0.0:
                    continue
                total = wa + wb + wc
                z = (wa * za + wb * zb + wc * zc) / total
                k = r * size + col
                if z > depth[k]:
                    depth[k] = z
                    value[k] = (wa * values[a] + wb * values[b] + wc * values[c]) / total
                    shade[k] = (wa * shades[a] + wb * shades[b] + wc * shades[c]) / total


def rasterise(
    cam: FloatArray, values: FloatArray, faces: IntArray, scale: float, size: int
) -> tuple[FloatArray, FloatArray]:
    """Draw a mesh into a ``size`` × ``size`` z-buffer, orthographic along camera z.

    Parameters
    ----------
    cam : (n, 3) float
      Vertices in camera coordinates, mm: x right, y up, z towards the viewer (larger
      is nearer), the image centre at x = y = 0.
    values : (n,) float
      Per-vertex value, interpolated linearly over each triangle.
    faces : (m, 3) int
      Triangles.
    scale : float
      Pixels per mm. Pixel ``(r, c)`` covers ``[c, c + 1) × [r, r + 1)`` in
      ``(x scale + size / 2, size / 2 − y scale)`` and is sampled at its centre.
    size : int
      Image width and height, px.

    Returns
    -------
    value : (size * size,) float
      Value at each pixel centre (row-major), from the nearest triangle covering it; NaN
      where none does.
    shade : (size * size,) float
      Shade there: two-sided Lambert with the light at the eye, ``0.55 + 0.45 |cos|`` of
      each triangle's normal to the view, averaged per vertex over its triangles and
      interpolated like the value (a noisy scan's facets would otherwise speckle the
      map); NaN where nothing is drawn.
    """
    cam = np.ascontiguousarray(cam, dtype=np.float64)
    values = np.ascontiguousarray(values, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    n = size * size
    depth = np.full(n, -np.inf)
    value = np.full(n, np.nan)
    shade = np.full(n, np.nan)
    shades = _vertex_shades(cam, faces)
    _draw(cam, values, shades, faces, float(scale), size, depth, value, shade)
    return value, shade
