"""The one-pass corner merge gives what trimesh's merge gives."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pmt_lab.evaluation import synthetic
from pmt_lab.evaluation.corners import merge_vertices


def _trimesh_merge(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    work = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    work.merge_vertices(merge_tex=True, merge_norm=True)
    return np.asarray(work.vertices), np.asarray(work.faces)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_merge_equals_trimesh_with_repeats_near_repeats_and_unused_vertices(seed: int) -> None:
    rng = np.random.default_rng(seed)
    base = rng.uniform(-30.0, 30.0, (3000, 3))
    grid = 1e-8  # trimesh.tol.merge: positions closer than this round together
    near = base[:400] + rng.choice([0.3, 0.49, 0.51, 0.7], (400, 3)) * grid
    at_zero = rng.uniform(-3.0, 3.0, (50, 3)) * grid  # tiny coordinates round to 0 together
    vertices = np.vstack([base, base[:1500], near, at_zero])[rng.permutation(4950)]
    faces = rng.integers(0, len(vertices), (6000, 3))
    faces[faces == 17] = 18  # vertex 17 unused
    ref_v, ref_f = _trimesh_merge(vertices, faces)
    v, f = merge_vertices(vertices, faces)
    assert len(v) < len(vertices) - 1500
    np.testing.assert_array_equal(v, ref_v)
    np.testing.assert_array_equal(f, ref_f)


def test_merge_of_distinct_vertices_is_the_input_itself() -> None:
    """An indexed mesh: nothing to merge (and the hash table grows past its first size)."""
    dome = synthetic.spherical_cap(spacing=0.5)
    vertices, faces = np.asarray(dome.vertices), np.asarray(dome.faces)
    assert len(vertices) > 4096
    v, f = merge_vertices(vertices, faces)
    assert v is vertices and f is faces
