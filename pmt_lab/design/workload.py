"""Work estimates that refuse a design before it starts when it could not finish.

The design's cost grows with the target's triangle count: the tessellation has a star
per triangle and the developability solve a dense-ish Gauss–Newton system over their
vertices. ``--rings 100000`` (6·10¹⁰ triangles) ran for minutes before failing and
``--remesh 0.001`` subdivided a dome towards 10¹⁰ triangles until the kernel killed it at
14 GB. The estimate is made from the target as given (area and edge length), before
anything is built, and the message says how large the request was and what is allowed.
"""

from __future__ import annotations

import math

import numpy as np

from pmt_lab.errors import BadInputError

#: Most target triangles a design accepts: 31 hexagonal rings (the built-in targets use
#: 2–4, 96 triangles at the paper's cell size; a mesh file resampled to that cell at the
#: size of the largest panel stays below it, so the panel check speaks first there).
MAX_TARGET_FACES = 6000


def hex_disk_faces(rings: int) -> int:
    """Triangles of a hexagonal disk of ``rings`` rings (``6 rings²``)."""
    return 6 * rings * rings


def check_rings(rings: int) -> None:
    """Refuse a ring count whose target would exceed :data:`MAX_TARGET_FACES`."""
    faces = hex_disk_faces(rings)
    if rings < 1 or faces > MAX_TARGET_FACES:
        largest = math.isqrt(MAX_TARGET_FACES // 6)
        raise BadInputError(
            f"--rings {rings}: {faces} target triangles; a design handles at most "
            f"{MAX_TARGET_FACES} (rings 1–{largest})"
        )


def remeshed_faces(vertices: np.ndarray, faces: np.ndarray, edge_length: float) -> int:
    """Estimated triangle count after subdividing to ``edge_length`` (mm): each triangle
    becomes about (its longest edge / edge_length)² pieces, at least itself."""
    p = np.asanyarray(vertices, dtype=np.float64)[np.asanyarray(faces)]
    longest = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2).max(axis=1)
    pieces = np.maximum(1.0, np.ceil(longest / edge_length)) ** 2
    return int(min(pieces.sum(), 1e18))


def check_remesh(vertices: np.ndarray, faces: np.ndarray, edge_length: float) -> None:
    """Refuse a remesh edge length that would exceed :data:`MAX_TARGET_FACES`."""
    estimate = remeshed_faces(vertices, faces, edge_length)
    if estimate > MAX_TARGET_FACES:
        raise BadInputError(
            f"--remesh {edge_length:g} mm: about {estimate:.3g} target triangles; a design "
            f"handles at most {MAX_TARGET_FACES} (use a longer edge length)"
        )


def check_target(faces: np.ndarray) -> None:
    """Refuse a target mesh with more than :data:`MAX_TARGET_FACES` triangles."""
    if len(faces) > MAX_TARGET_FACES:
        raise BadInputError(
            f"the target has {len(faces)} triangles; a design handles at most "
            f"{MAX_TARGET_FACES} (decimate it, or design a smaller patch)"
        )
