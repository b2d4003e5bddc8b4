"""Edge distance and shells on analytic cases: a flat disk and a spherical cap."""

from __future__ import annotations

import numpy as np
import pytest

from pmt_lab.evaluation import synthetic
from pmt_lab.evaluation.closest import TriangleIndex
from pmt_lab.evaluation.shells import (
    boundary_edges,
    distance_to_segments,
    edge_distance_euclidean,
    edge_distance_geodesic,
    shell_profile,
)

RADIUS = 25.0


def _ring_points(radii: np.ndarray, per_ring: int = 90) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, per_ring, endpoint=False) + 0.013
    r, a = np.meshgrid(radii, a, indexing="ij")
    return np.column_stack([(r * np.cos(a)).ravel(), (r * np.sin(a)).ravel()])


def test_boundary_of_a_disk_is_its_rim() -> None:
    disk = synthetic.flat_disk(RADIUS, spacing=1.0)
    edges = boundary_edges(disk.faces)
    rim = np.unique(edges)
    np.testing.assert_allclose(np.linalg.norm(disk.vertices[rim, :2], axis=1), RADIUS)
    assert len(edges) == len(rim)  # one closed loop


def test_segment_distance_equals_brute_force() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(200, 3)) * 10, rng.normal(size=(200, 3)) * 10
    p = rng.normal(size=(500, 3)) * 30
    ab = b - a
    t = np.clip(np.einsum("pk,sk->ps", p, ab) - np.einsum("sk,sk->s", a, ab), 0, None)
    t = np.clip(t / np.einsum("sk,sk->s", ab, ab), 0.0, 1.0)
    brute = np.linalg.norm(p[:, None] - (a + t[..., None] * ab), axis=2).min(axis=1)
    np.testing.assert_allclose(distance_to_segments(p, a, b), brute, atol=1e-12)


def test_flat_disk_shells_are_analytic() -> None:
    """On a disk of radius 25 mm a point at radius r is 25 - r from the edge (less at
    most the rim polygon's sagitta, ~0.005 mm here), and a point lifted by h deviates
    by h."""
    disk = synthetic.flat_disk(RADIUS, spacing=1.0)
    radii = np.arange(0.5, RADIUS, 1.0)  # mid-shell, never on a shell boundary
    xy = _ring_points(radii)
    r = np.linalg.norm(xy, axis=1)
    lift = 0.01 * r**2  # deviation grows towards the rim
    pts = np.column_stack([xy, lift])
    found = TriangleIndex(disk.vertices, disk.faces, backend="numpy").query(pts)
    np.testing.assert_allclose(found.distance, lift, atol=1e-12)
    edge = edge_distance_euclidean(disk, found.points)
    n_rim = len(boundary_edges(disk.faces))
    sagitta = RADIUS * (1.0 - np.cos(np.pi / n_rim))  # rim chords lie inside the circle
    assert sagitta < 0.0051
    assert (edge <= RADIUS - r + 1e-12).all()
    assert (edge >= RADIUS - r - sagitta - 1e-12).all()
    diag = float(np.linalg.norm(disk.extents))
    shells = shell_profile(edge, found.distance, diag, width=2.0)
    assert len(shells) == 13
    for k, shell in enumerate(shells):
        inside = (RADIUS - r >= 2.0 * k) & (RADIUS - r < 2.0 * k + 2.0)
        assert shell.n == int(inside.sum())
        assert shell.mean_deviation_mm == pytest.approx(lift[inside].mean(), abs=1e-12)
        assert shell.mean_deviation_pct == pytest.approx(100 * lift[inside].mean() / diag)


def test_spherical_cap_edge_distance_is_the_chord_to_the_rim() -> None:
    """On a cap with sphere radius R and rim at polar angle θ0, a point at polar angle θ
    is 2 R sin((θ0 - θ)/2) from the rim in a straight line and R (θ0 - θ) along it."""
    base, height = 20.0, 8.0
    cap = synthetic.spherical_cap(base, height, spacing=0.5)
    sphere = (base**2 + height**2) / (2 * height)
    theta0 = np.arcsin(base / sphere)
    theta = np.linspace(0.02, 0.95, 12) * theta0
    az = np.linspace(0.0, 2 * np.pi, 40, endpoint=False) + 0.05
    th, a = np.meshgrid(theta, az, indexing="ij")
    on_sphere = sphere * np.column_stack(
        [
            np.sin(th).ravel() * np.cos(a).ravel(),
            np.sin(th).ravel() * np.sin(a).ravel(),
            np.cos(th).ravel(),
        ]
    ) - [0.0, 0.0, sphere - height]
    found = TriangleIndex(cap.vertices, cap.faces).query(on_sphere)
    assert found.distance.max() < 0.01  # chordal error of the mesh
    chord = 2 * sphere * np.sin((theta0 - th.ravel()) / 2)
    np.testing.assert_allclose(edge_distance_euclidean(cap, found.points), chord, atol=0.01)
    geodesic = edge_distance_geodesic(cap, found.points, found.face)
    arc = sphere * (theta0 - th.ravel())
    # Dijkstra over mesh edges: zig-zag paths are longer, by ~2 % typically and up to
    # ~9 % in the worst direction on this mesh (measured; the docstring says so).
    rel = (geodesic - arc) / arc
    assert -0.01 < rel.min() and rel.max() < 0.10
    assert 0.0 < np.median(rel) < 0.03


def test_empty_shells_in_between_are_kept() -> None:
    shells = shell_profile(np.array([0.5, 0.7, 6.1]), np.array([1.0, 3.0, 5.0]), 100.0)
    assert [s.n for s in shells] == [2, 0, 0, 1]
    assert shells[0].mean_deviation_mm == pytest.approx(2.0)
    assert shells[1].mean_deviation_mm is None and shells[1].mean_deviation_pct is None
    assert shells[3].mean_deviation_pct == pytest.approx(5.0)


@pytest.mark.parametrize(
    "surface",
    [
        synthetic.spherical_cap(20.0, 8.0, spacing=1.5),
        synthetic.spherical_cap(20.8, 9.0, spacing=0.5),
        synthetic.saddle(20.0, spacing=1.0),
        synthetic.asymmetric_patch(30.0, spacing=1.5),
    ],
)
def test_per_face_edge_distance_equals_the_plain_search(surface: object) -> None:
    """The per-face candidate lists (the fast path) give the exact answer of the plain
    certified segment search, including points near the outline's medial axis (a dome's
    apex, where the whole rim is nearly equidistant) and the faces' corners and edge
    midpoints, where the convexity test that shortens the lists is tight."""
    import trimesh

    assert isinstance(surface, trimesh.Trimesh)
    rng = np.random.default_rng(4)
    faces = rng.integers(0, len(surface.faces), 20_000)
    w = rng.dirichlet([1.0, 1.0, 1.0], len(faces))
    w[:3000] = np.eye(3)[rng.integers(0, 3, 3000)]  # corners
    w[3000:6000] = np.roll([[0.5, 0.5, 0.0]], rng.integers(0, 3), axis=1)  # edge midpoints
    tri = np.asarray(surface.vertices)[np.asarray(surface.faces)[faces]]
    points = np.einsum("nk,nkd->nd", w, tri)
    near_apex = np.linalg.norm(np.asarray(surface.vertices)[:, :2], axis=1).argmin()
    apex_faces = np.flatnonzero((np.asarray(surface.faces) == near_apex).any(axis=1))
    faces = np.concatenate([faces, np.repeat(apex_faces, 50)])
    w_apex = rng.dirichlet([1.0, 1.0, 1.0], 50 * len(apex_faces))
    points = np.vstack(
        [
            points,
            np.einsum(
                "nk,nkd->nd",
                w_apex,
                np.asarray(surface.vertices)[np.asarray(surface.faces)[faces[20_000:]]],
            ),
        ]
    )
    fast = edge_distance_euclidean(surface, points, faces)
    plain = edge_distance_euclidean(surface, points)
    np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-12)


def test_boundary_edges_are_the_edges_used_once() -> None:
    """Sorted pairs in lexicographic order; an edge shared by three faces is not free."""
    mesh = synthetic.asymmetric_patch(30.0, spacing=1.5)
    faces = np.vstack([np.asarray(mesh.faces), [[0, 1, len(mesh.vertices)]]])
    edges = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    np.testing.assert_array_equal(boundary_edges(faces), unique[counts == 1])
    assert boundary_edges(np.zeros((0, 3), dtype=np.int64)).shape == (0, 2)
