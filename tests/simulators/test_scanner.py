"""The simulated structured-light scanner: visible side, noise, grazing holes, STL."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from pmt_lab.evaluation import evaluate
from pmt_lab.evaluation.closest import TriangleIndex
from pmt_lab.evaluation.meshes import clean_mesh, load_mesh
from pmt_lab.evaluation.synthetic import spherical_cap
from pmt_lab.simulators.scanner import ScanParameterError, scan_surface, write_stl


def _sphere(radius: float = 20.0) -> trimesh.Trimesh:
    sphere: trimesh.Trimesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    return sphere


def _square(size: float, z: float, n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    x = np.linspace(-size / 2, size / 2, n + 1)
    xx, yy = np.meshgrid(x, x, indexing="ij")
    v = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    lower = np.stack([a, b, d], -1).reshape(-1, 3)
    upper = np.stack([a, d, c], -1).reshape(-1, 3)
    f = np.concatenate([lower, upper])
    return v, f


def test_scan_of_a_target_evaluates_to_the_noise_level() -> None:
    cap = spherical_cap(spacing=1.0)
    noise = 0.05
    scan = scan_surface(cap.vertices, cap.faces, seed=3, spacing_mm=0.4, noise_mm=noise)
    assert 5_000 < len(scan.vertices) < 50_000
    result = evaluate(scan, cap, seed=0)
    # Depth noise along the ray, seen along the surface normal: mean |N(0, σ)| · cos ≤ 0.8 σ.
    assert 0.5 * noise < result.stats.mean_mm < 0.8 * noise
    assert result.stats.rms_mm == pytest.approx(noise, rel=0.3)
    exact = scan_surface(cap.vertices, cap.faces, seed=3, spacing_mm=0.4, noise_mm=0.0)
    found = TriangleIndex(cap.vertices, cap.faces).query(np.asarray(exact.vertices))
    assert float(found.distance.max()) < 1e-9


def test_the_hidden_side_of_a_closed_shape_is_absent() -> None:
    sphere = _sphere()
    scan = scan_surface(sphere.vertices, sphere.faces, seed=0, spacing_mm=0.5, noise_mm=0.0)
    z = np.asarray(scan.vertices)[:, 2]
    assert z.min() > 0.0  # nothing of the lower hemisphere
    tilted = scan_surface(
        sphere.vertices, sphere.faces, seed=0, view=(1, 0, 0), spacing_mm=0.5, noise_mm=0.0
    )
    assert np.asarray(tilted.vertices)[:, 0].min() > 0.0


def test_a_sheet_behind_another_is_seen_only_around_it() -> None:
    top_v, top_f = _square(10.0, 5.0)
    low_v, low_f = _square(30.0, 0.0)
    v = np.concatenate([top_v, low_v])
    f = np.concatenate([top_f, low_f + len(top_v)])
    scan = scan_surface(v, f, seed=1, spacing_mm=0.25, noise_mm=0.01)
    p = np.asarray(scan.vertices)
    lower = p[:, 2] < 2.5
    under_top = (np.abs(p[:, 0]) < 4.5) & (np.abs(p[:, 1]) < 4.5)
    assert not (lower & under_top).any()
    assert (lower & ~under_top).sum() > 1000
    assert (~lower).sum() > 1000
    # No triangle bridges the 5 mm step at the top sheet's edge.
    edges = np.asarray(scan.vertices)[scan.faces]
    assert np.ptp(edges[:, :, 2], axis=1).max() < 1.0


def test_grazing_regions_are_holes() -> None:
    sphere = _sphere()
    scan = scan_surface(
        sphere.vertices, sphere.faces, seed=0, spacing_mm=0.5, noise_mm=0.0, max_angle_deg=60.0
    )
    z = np.asarray(scan.vertices)[:, 2]
    # The sphere's normal at height z is at arccos(z / R) from the view: a 60° cut-off
    # leaves z >= R cos 60° = 10 mm (less a facet of the icosphere).
    assert z.min() > 20.0 * np.cos(np.radians(60.0)) - 0.5
    assert scan.metadata["grazing_holes"] > 0
    wide = scan_surface(
        sphere.vertices, sphere.faces, seed=0, spacing_mm=0.5, noise_mm=0.0, max_angle_deg=85.0
    )
    assert len(wide.vertices) > len(scan.vertices)


def test_a_wall_seen_edge_on_gives_nothing() -> None:
    v, f = _square(20.0, 0.0)
    wall = v[:, [0, 2, 1]]  # the x-z plane, seen from +z
    tilt = np.radians(5.0)
    wall[:, 2], wall[:, 1] = wall[:, 2] * np.cos(tilt), wall[:, 2] * np.sin(tilt)
    with pytest.raises(ScanParameterError, match="grazing"):
        scan_surface(wall, f, seed=0, spacing_mm=0.2)


def test_the_scan_is_deterministic_with_a_seed_and_faces_the_camera() -> None:
    cap = spherical_cap(spacing=2.0)
    a = scan_surface(cap.vertices, cap.faces, seed=7, spacing_mm=0.5)
    b = scan_surface(cap.vertices, cap.faces, seed=7, spacing_mm=0.5)
    c = scan_surface(cap.vertices, cap.faces, seed=8, spacing_mm=0.5)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert not np.array_equal(a.vertices, c.vertices)
    assert (np.asarray(a.face_normals) @ np.array([0.0, 0.0, 1.0]) > 0).all()
    assert a.metadata["isolated"] >= 0 and a.metadata["hits"] <= a.metadata["rays"]


def test_default_resolution_gives_a_few_hundred_thousand_vertices() -> None:
    cap = spherical_cap(spacing=2.0)
    scan = scan_surface(cap.vertices, cap.faces, seed=0)
    assert 150_000 < len(scan.vertices) < 600_000


@settings(max_examples=15, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(20.0, 80.0))
def test_every_sample_lies_on_the_visible_side(x: float, y: float, z: float, angle: float) -> None:
    view = np.array([x, y, z])
    if np.linalg.norm(view) < 0.1:
        view = np.array([0.0, 0.0, 1.0])
    d = view / np.linalg.norm(view)
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=15.0)
    scan = scan_surface(
        sphere.vertices,
        sphere.faces,
        seed=0,
        view=tuple(view),
        spacing_mm=0.8,
        noise_mm=0.0,
        max_angle_deg=angle,
    )
    p = np.asarray(scan.vertices)
    found = TriangleIndex(np.asarray(sphere.vertices), np.asarray(sphere.faces)).query(p)
    assert float(found.distance.max()) < 1e-9
    # Facets of the icosphere tilt by up to ~5° from the sphere's normal.
    assert (p @ d).min() > 15.0 * np.cos(np.radians(min(angle + 6.0, 90.0))) - 1e-6
    assert (np.asarray(scan.face_normals) @ d > 0).all()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"spacing_mm": 0.0}, "spacing_mm"),
        ({"spacing_mm": float("nan")}, "spacing_mm"),
        ({"spacing_mm": 1e-4}, "rays"),
        ({"noise_mm": -0.01}, "noise_mm"),
        ({"max_angle_deg": 90.0}, "max_angle_deg"),
        ({"max_angle_deg": 0.0}, "max_angle_deg"),
        ({"view": (0.0, 0.0, 0.0)}, "view"),
        ({"view": (0.0, 1.0)}, "view"),
        ({"seed": 1.5}, "seed"),
    ],
)
def test_malformed_parameters_are_rejected(kwargs: dict[str, object], message: str) -> None:
    cap = spherical_cap(spacing=4.0)
    args: dict[str, object] = {"seed": 0, **kwargs}
    with pytest.raises(ScanParameterError, match=message):
        scan_surface(cap.vertices, cap.faces, **args)  # type: ignore[arg-type]


def test_malformed_meshes_are_rejected() -> None:
    cap = spherical_cap(spacing=4.0)
    v, f = np.asarray(cap.vertices), np.asarray(cap.faces)
    with pytest.raises(ScanParameterError, match="vertices must have shape"):
        scan_surface(v[:, :2], f, seed=0)
    nan = v.copy()
    nan[3, 1] = np.nan
    with pytest.raises(ScanParameterError, match="NaN"):
        scan_surface(nan, f, seed=0)
    with pytest.raises(ScanParameterError, match="face indices"):
        scan_surface(v, f + len(v), seed=0)
    with pytest.raises(ScanParameterError, match="integer"):
        scan_surface(v, f.astype(float), seed=0)
    with pytest.raises(ScanParameterError, match="faces must have shape"):
        scan_surface(v, f[:, :2], seed=0)


def test_binary_stl_round_trips_through_the_scan_importer(tmp_path: Path) -> None:
    cap = spherical_cap(spacing=2.0)
    scan = scan_surface(cap.vertices, cap.faces, seed=2, spacing_mm=0.6)
    path = write_stl(scan, tmp_path / "film.stl")
    raw = path.read_bytes()
    assert len(raw) == 84 + 50 * len(scan.faces)
    assert int(np.frombuffer(raw[80:84], "<u4")[0]) == len(scan.faces)
    loaded, report = clean_mesh(load_mesh(path), source=str(path))
    assert report.faces == len(scan.faces)
    assert report.vertices == len(scan.vertices)
    a = np.asarray(scan.vertices)
    b = np.asarray(loaded.vertices)
    a = a[np.lexsort(a.T)]
    b = b[np.lexsort(b.T)]
    assert np.abs(a - b).max() < 1e-5  # float32 in the file
    assert not list(tmp_path.glob("*.part"))
    with pytest.raises(ScanParameterError, match="no triangles"):
        write_stl(trimesh.Trimesh(np.zeros((3, 3)), np.zeros((0, 3), int)), tmp_path / "e.stl")
