"""Exact closest points: the region test, the certified KD-tree search, libigl agreement."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pmt_lab.evaluation import synthetic
from pmt_lab.evaluation.closest import (
    TriangleIndex,
    closest_point_on_triangles,
    spatial_order,
)

coords = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


def _brute_force(points: Any, vertices: Any, faces: Any) -> np.ndarray:
    """Every point against every face (the definition, no acceleration)."""
    p = np.asarray(points, dtype=float)
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    n, m = len(p), len(tri)
    _, d = closest_point_on_triangles(np.repeat(p, m, axis=0), np.tile(tri, (n, 1, 1)))
    return np.asarray(np.sqrt(d.reshape(n, m).min(axis=1)), dtype=np.float64)


def test_regions_of_one_triangle() -> None:
    tri = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    cases = {
        (1.0, 1.0, 2.0): (1.0, 1.0, 0.0),  # over the interior
        (-1.0, -1.0, 0.0): (0.0, 0.0, 0.0),  # vertex A
        (6.0, -1.0, 1.0): (4.0, 0.0, 0.0),  # vertex B
        (-1.0, 5.0, 0.0): (0.0, 3.0, 0.0),  # vertex C
        (2.0, -2.0, 0.0): (2.0, 0.0, 0.0),  # edge AB
        (-2.0, 1.5, 1.0): (0.0, 1.5, 0.0),  # edge AC
        (4.0, 3.0, 0.0): (2.56, 1.08, 0.0),  # edge BC: foot of the perpendicular
    }
    pts = np.array(list(cases))
    expected = np.array(list(cases.values()))
    closest, d2 = closest_point_on_triangles(pts, np.repeat(tri[None], len(pts), axis=0))
    np.testing.assert_allclose(closest, expected, atol=1e-12)
    np.testing.assert_allclose(d2, ((pts - expected) ** 2).sum(axis=1), atol=1e-12)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    tri=arrays(np.float64, (3, 3), elements=coords),
    point=arrays(np.float64, (3,), elements=coords),
)
def test_closest_point_is_on_the_triangle_and_no_sample_is_closer(tri, point) -> None:
    ab, ac = tri[1] - tri[0], tri[2] - tri[0]
    if np.linalg.norm(np.cross(ab, ac)) < 1e-3:  # degenerate: not a triangle
        return
    closest, d2 = closest_point_on_triangles(point[None], tri[None])
    # On the triangle: barycentric weights non-negative.
    gram = np.array([[ab @ ab, ab @ ac], [ab @ ac, ac @ ac]])
    v, w = np.linalg.solve(gram, [ab @ (closest[0] - tri[0]), ac @ (closest[0] - tri[0])])
    assert v >= -1e-9 and w >= -1e-9 and v + w <= 1.0 + 1e-9
    # No point of a dense barycentric grid is closer.
    s = np.linspace(0.0, 1.0, 41)
    gv, gw = np.meshgrid(s, s)
    keep = gv + gw <= 1.0
    grid = tri[0] + np.outer(gv[keep], ab) + np.outer(gw[keep], ac)
    assert np.sqrt(d2[0]) <= np.linalg.norm(grid - point, axis=1).min() + 1e-9


def _noisy_queries(mesh: trimesh.Trimesh, n: int, spread: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = mesh.vertices[rng.integers(0, len(mesh.vertices), n)]
    return base + rng.normal(0.0, spread, (n, 3))


@pytest.mark.parametrize("spread", [0.05, 1.0, 10.0, 40.0])
def test_numpy_index_equals_brute_force(spread: float) -> None:
    """Near, far and very far points (the certificate's fallbacks) are all exact."""
    mesh = synthetic.saddle(half_width=10.0, spacing=1.5)
    pts = _noisy_queries(mesh, 300, spread, seed=3)
    result = TriangleIndex(mesh.vertices, mesh.faces, backend="numpy").query(pts)
    assert result.exact.all()
    expected = _brute_force(pts, mesh.vertices, mesh.faces)
    np.testing.assert_allclose(result.distance, expected, rtol=0.0, atol=1e-10)
    # The reported point is on the reported face, at the reported distance.
    np.testing.assert_allclose(
        np.linalg.norm(result.points - pts, axis=1), result.distance, atol=1e-10
    )


def test_unexact_query_is_an_upper_bound() -> None:
    mesh = synthetic.saddle(half_width=10.0, spacing=1.0)
    pts = _noisy_queries(mesh, 500, 5.0, seed=4)
    index = TriangleIndex(mesh.vertices, mesh.faces, backend="numpy")
    exact = index.query(pts).distance
    rough = index.query(pts, exact=False)
    assert (rough.distance >= exact - 1e-12).all()
    np.testing.assert_allclose(rough.distance[rough.exact], exact[rough.exact], atol=1e-12)
    assert (index.lower_bound(pts) <= exact + 1e-12).all()


def test_agrees_with_libigl_to_a_nanometre() -> None:
    """The independent implementation the acceptance list asks for (libigl's AABB tree)."""
    igl = pytest.importorskip("igl")
    mesh = synthetic.spherical_cap(spacing=0.7)
    pts = _noisy_queries(mesh, 20000, 0.5, seed=5)
    ours = TriangleIndex(mesh.vertices, mesh.faces, backend="numpy").query(pts)
    sq, face, _ = igl.point_mesh_squared_distance(
        pts, np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)
    )
    np.testing.assert_allclose(ours.distance, np.sqrt(sq), rtol=0, atol=1e-6)
    assert np.abs(ours.distance - np.sqrt(sq)).max() < 1e-9


def test_igl_backend_matches_numpy_backend() -> None:
    pytest.importorskip("igl")
    mesh = synthetic.asymmetric_patch(spacing=1.0)
    pts = _noisy_queries(mesh, 3000, 2.0, seed=6)
    a = TriangleIndex(mesh.vertices, mesh.faces, backend="numpy").query(pts)
    b = TriangleIndex(mesh.vertices, mesh.faces, backend="igl").query(pts)
    np.testing.assert_allclose(a.distance, b.distance, atol=1e-9)
    np.testing.assert_allclose(a.points, b.points, atol=1e-7)


@pytest.mark.parametrize("backend", ["numpy", "igl"])
def test_large_queries_in_z_order_give_the_same_answers(backend: str) -> None:
    """A query large enough to be answered in Z-order returns, point by point, exactly
    what the same points give in their own order."""
    if backend == "igl":
        pytest.importorskip("igl")
    mesh = synthetic.spherical_cap(spacing=1.0)
    pts = _noisy_queries(mesh, 70_000, 0.5, seed=8)
    pts = pts[np.random.default_rng(9).permutation(len(pts))]
    index = TriangleIndex(mesh.vertices, mesh.faces, backend=backend)  # type: ignore[arg-type]
    whole = index.query(pts)
    parts = [index.query(pts[i : i + 10_000]) for i in range(0, len(pts), 10_000)]
    np.testing.assert_array_equal(whole.distance, np.concatenate([q.distance for q in parts]))
    np.testing.assert_array_equal(whole.points, np.concatenate([q.points for q in parts]))
    np.testing.assert_array_equal(whole.face, np.concatenate([q.face for q in parts]))
    assert whole.exact.all()


def test_spatial_order_is_a_permutation_that_keeps_neighbours_close() -> None:
    pts = np.random.default_rng(10).random((50_000, 3)) * [60.0, 40.0, 10.0]
    order = spatial_order(pts)
    np.testing.assert_array_equal(np.sort(order), np.arange(len(pts)))
    step = np.linalg.norm(np.diff(pts[order], axis=0), axis=1).mean()
    assert step < 0.1 * np.linalg.norm(np.diff(pts, axis=0), axis=1).mean()
    assert len(spatial_order(np.ones((5, 3)))) == 5


def test_offset_surface_has_the_offset_as_distance() -> None:
    """Points pushed out along a sphere's normals by 0.8 mm are 0.8 mm from the cap."""
    cap = synthetic.spherical_cap(base_radius=20.0, height=8.0, spacing=1.0)
    centre = np.array([0.0, 0.0, 8.0 - (20.0**2 + 8.0**2) / 16.0])
    pts = cap.vertices + 0.8 * (cap.vertices - centre) / np.linalg.norm(
        cap.vertices - centre, axis=1, keepdims=True
    )
    d = TriangleIndex(cap.vertices, cap.faces, backend="numpy").query(pts).distance
    np.testing.assert_allclose(d, 0.8, atol=1e-9)


def test_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="no faces"):
        TriangleIndex(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))
    index = TriangleIndex(np.eye(3), [[0, 1, 2]], backend="numpy")
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        index.query(np.zeros((4, 2)))
