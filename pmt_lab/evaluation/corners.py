"""
corners.py
----------
The merge of the corners an STL repeats (every triangle stores its own three), in one
pass over a hash table instead of a sort.

A 1 M-vertex scan exported as STL holds about 6 M corners; sorting them to find the
equal ones was most of the time of reading a scan. :func:`merge_vertices` gives exactly
the result of ``trimesh.Trimesh.merge_vertices`` (coordinates rounded to
``trimesh.tol.merge``, the first occurrence of each rounded position kept, in order of
first occurrence, unreferenced vertices dropped), which ``tests/evaluation/test_meshes.py``
checks against trimesh itself. This module only merges; reading and validation are
:mod:`pmt_lab.evaluation.meshes`'.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
import trimesh
from numpy.typing import NDArray

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_F = TypeVar("_F", bound=Callable[..., Any])


def _compiled(func: _F) -> _F:
    """``numba.njit`` with numba's on-disk cache, releasing the GIL, typed for mypy."""
    return cast(_F, numba.njit(cache=True, nogil=True, error_model="numpy")(func))


@_compiled
def _slot(a: np.int64, b: np.int64, c: np.int64, mask: int) -> int:
    h = (a * np.int64(-7046029254386353131) + b) * np.int64(7154936446539001881) + c
    return int((h ^ (h >> 29)) & mask)


@_compiled
def _first_occurrences(
    vertices: FloatArray,
    factor: float,
    referenced: NDArray[np.bool_],
    inverse: IntArray,
    kept: IntArray,
) -> int:
    """Number the referenced vertices' rounded positions by first occurrence (``inverse``,
    ``kept`` filled); return how many distinct positions there are."""
    n = vertices.shape[0]
    rows = np.empty((n, 3), dtype=np.int64)  # rounded positions of the kept vertices
    capacity = 1024
    while capacity < n // 2:  # an STL's corners are ~6 per position; grown below if not
        capacity *= 2
    table = np.full(capacity, -1, dtype=np.int64)  # slot -> position number
    distinct = 0
    for i in range(n):
        if not referenced[i]:
            continue
        a = np.int64(np.rint(vertices[i, 0] * factor))
        b = np.int64(np.rint(vertices[i, 1] * factor))
        c = np.int64(np.rint(vertices[i, 2] * factor))
        mask = capacity - 1
        slot = _slot(a, b, c, mask)
        while True:
            at = table[slot]
            if at < 0:
                table[slot] = distinct
                rows[distinct, 0], rows[distinct, 1], rows[distinct, 2] = a, b, c
                inverse[i] = distinct
                kept[distinct] = i
                distinct += 1
                break
            if rows[at, 0] == a and rows[at, 1] == b and rows[at, 2] == c:
                inverse[i] = at
                break
            slot = (slot + 1) & mask
        if 2 * distinct > capacity:  # keep the table at most half full
            capacity *= 2
            mask = capacity - 1
            table = np.full(capacity, -1, dtype=np.int64)
            for k in range(distinct):
                slot = _slot(rows[k, 0], rows[k, 1], rows[k, 2], mask)
                while table[slot] >= 0:
                    slot = (slot + 1) & mask
                table[slot] = k
    return distinct


def merge_vertices(vertices: FloatArray, faces: IntArray) -> tuple[FloatArray, IntArray]:
    """Coincident vertices merged exactly as ``trimesh.Trimesh.merge_vertices`` does.

    Parameters
    ----------
    vertices : (n, 3) float
      Vertices, mm.
    faces : (m, 3) int
      Triangles.

    Returns
    -------
    vertices : (k, 3) float
      The first occurrence of each distinct rounded position among the referenced
      vertices, in order of first occurrence (the inputs themselves when nothing merges
      and every vertex is used).
    faces : (m, 3) int
      The triangles renumbered.
    """
    # trimesh rounds ``vertices * 10**digits`` to integers and compares those.
    factor = float(10 ** trimesh.util.decimal_to_digits(trimesh.tol.merge))
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    referenced = np.zeros(len(v), dtype=bool)
    referenced[faces] = True
    inverse = np.zeros(len(v), dtype=np.int64)
    kept = np.empty(len(v), dtype=np.int64)
    distinct = int(_first_occurrences(v, factor, referenced, inverse, kept))
    if distinct == len(vertices):
        return vertices, faces
    return vertices[kept[:distinct]], inverse[faces]
