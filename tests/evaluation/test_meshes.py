"""Import and validation: every bad scan gets its own message."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pmt_lab.errors import BadInputError
from pmt_lab.evaluation import evaluate, synthetic
from pmt_lab.evaluation.meshes import check_scale, clean_mesh, face_areas, load_mesh


def _write(mesh: trimesh.Trimesh, path: Path) -> Path:
    mesh.export(str(path))
    return path


def test_stl_ply_obj_round_trip(tmp_path: Path) -> None:
    dome = synthetic.spherical_cap(spacing=2.0)
    for suffix in (".stl", ".ply", ".obj"):
        raw = load_mesh(_write(dome, tmp_path / f"dome{suffix}"))
        cleaned, report = clean_mesh(raw, source=suffix)
        assert report.faces == len(dome.faces)
        assert report.vertices == len(dome.vertices)  # STL corners merged back
        assert report.components == 1
        assert report.diagonal_mm == pytest.approx(np.linalg.norm(dome.extents))


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(BadInputError, match="does not exist"):
        load_mesh(tmp_path / "nope.stl")


def test_unknown_suffix(tmp_path: Path) -> None:
    path = tmp_path / "scan.xyz"
    path.write_text("1 2 3\n")
    with pytest.raises(BadInputError, match="unknown type .xyz; expected STL, PLY or OBJ"):
        load_mesh(path)


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "scan.stl"
    path.write_bytes(b"")
    with pytest.raises(BadInputError, match="empty"):
        load_mesh(path)


def test_not_a_mesh_file(tmp_path: Path) -> None:
    path = tmp_path / "scan.ply"
    path.write_text("this is a lab notebook, not a mesh\n")
    with pytest.raises(BadInputError, match="is not a PLY mesh"):
        load_mesh(path)


def test_point_cloud_is_not_a_mesh(tmp_path: Path) -> None:
    cloud = trimesh.PointCloud(np.random.default_rng(0).random((50, 3)))  # type: ignore[no-untyped-call]
    path = tmp_path / "cloud.ply"
    cloud.export(str(path))  # type: ignore[no-untyped-call]
    with pytest.raises(BadInputError, match="no triangles|holds no triangle mesh"):
        load_mesh(path)


def test_empty_mesh_object() -> None:
    with pytest.raises(BadInputError, match="is empty"):
        clean_mesh(trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int)))


def test_nan_vertices() -> None:
    dome = synthetic.spherical_cap(spacing=2.0)
    v = np.array(dome.vertices)
    v[[3, 7], 1] = np.nan
    with pytest.raises(
        BadInputError, match=r"non-finite coordinates \(NaN/inf\) at vertex 3 \(2 of "
    ):
        clean_mesh(trimesh.Trimesh(v, dome.faces, process=False))


def test_degenerate_faces_and_fragments_are_dropped_and_counted() -> None:
    dome = synthetic.spherical_cap(spacing=2.0)
    dust = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    dust.apply_translation((100.0, 0.0, 0.0))
    v = np.vstack([dome.vertices, dust.vertices])
    f = np.vstack([dome.faces, dust.faces + len(dome.vertices), [[0, 0, 1], [1, 2, 1]]])
    cleaned, report = clean_mesh(trimesh.Trimesh(v, f, process=False))
    assert report.degenerate_faces == 2
    assert report.components == 2
    assert report.faces_dropped_components == len(dust.faces)
    assert report.faces == len(dome.faces)
    assert len(cleaned.vertices) == len(dome.vertices)


def _reports(scale: float):
    dome = synthetic.spherical_cap(spacing=2.0)
    _, target = clean_mesh(dome, role="target", source="dome")
    scan_mesh = dome.copy()
    scan_mesh.apply_scale(scale)  # type: ignore[no-untyped-call]
    _, scan = clean_mesh(scan_mesh, source="scan.stl")
    return scan, target


def test_metres_instead_of_mm() -> None:
    scan, target = _reports(0.001)
    with pytest.raises(BadInputError, match="looks like metres: scale the scan by 1000"):
        check_scale(scan, target)


def test_inches_instead_of_mm() -> None:
    scan, target = _reports(1.0 / 25.4)
    with pytest.raises(BadInputError, match="looks like inches"):
        check_scale(scan, target)


def test_far_too_big() -> None:
    scan, target = _reports(4.0)
    with pytest.raises(BadInputError, match="outside 1/2.5..2.5; is this a scan of this sample"):
        check_scale(scan, target)


def test_right_size_passes() -> None:
    scan, target = _reports(1.03)
    check_scale(scan, target)


def test_scan_of_something_else_entirely() -> None:
    """A ball of the dome's size (a calibration sphere, say) is rejected unless allowed."""
    dome = synthetic.spherical_cap(spacing=1.5)
    ball = trimesh.creation.icosphere(subdivisions=3, radius=25.0)
    with pytest.raises(BadInputError, match="does not match target|its area is"):
        evaluate(ball, dome, backend="numpy")
    result = evaluate(ball, dome, backend="numpy", allow_mismatch=True)
    assert result.stats.mean_pct > 10.0


def _trimesh_clean_reference(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """trimesh's own merge, as the importer did it before its no-op shortcut."""
    work = trimesh.Trimesh(
        vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces), process=False
    )
    work.merge_vertices(merge_tex=True, merge_norm=True)
    return np.asarray(work.vertices), np.asarray(work.faces)


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".obj"])
def test_fast_import_paths_give_what_trimesh_gives(tmp_path: Path, suffix: str) -> None:
    """The direct PLY parse and the merge shortcut change nothing: the same arrays as
    ``trimesh.load`` plus ``merge_vertices``, for indexed (PLY, OBJ) and unindexed (STL)
    files, and for a PLY with duplicated and unreferenced vertices."""
    dome = synthetic.spherical_cap(spacing=1.5)
    path = _write(dome, tmp_path / f"dome{suffix}")
    raw = load_mesh(path)
    slow = trimesh.load(str(path), file_type=suffix[1:], force="mesh", process=False)
    assert isinstance(slow, trimesh.Trimesh)
    np.testing.assert_array_equal(np.asarray(raw.vertices), np.asarray(slow.vertices))
    np.testing.assert_array_equal(np.asarray(raw.faces), np.asarray(slow.faces))
    ref_v, ref_f = _trimesh_clean_reference(slow)
    cleaned, _ = clean_mesh(raw)
    np.testing.assert_array_equal(np.asarray(cleaned.vertices), ref_v)
    np.testing.assert_array_equal(np.asarray(cleaned.faces), ref_f)


def test_merge_equals_trimesh_for_duplicates_and_unreferenced() -> None:
    dome = synthetic.spherical_cap(spacing=1.5)
    v = np.vstack([dome.vertices, dome.vertices[:5] + 1e-12, [[99.0, 99.0, 99.0]]])
    f = np.array(dome.faces)
    f[:5, 0] = len(dome.vertices) + np.arange(5)  # near-duplicates in use, one unused
    mesh = trimesh.Trimesh(v, f, process=False)
    ref_v, ref_f = _trimesh_clean_reference(mesh)
    assert len(ref_v) < len(v) - 1
    cleaned, report = clean_mesh(mesh)
    np.testing.assert_array_equal(np.asarray(cleaned.vertices), ref_v)
    np.testing.assert_array_equal(np.asarray(cleaned.faces), ref_f)
    assert report.vertices == len(dome.vertices)


def test_face_areas_equal_the_cross_product_formula() -> None:
    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(500, 3)) * 20.0 + 100.0
    faces = rng.integers(0, 500, (2000, 3))
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    expected = 0.5 * np.linalg.norm(cross, axis=1)
    np.testing.assert_allclose(face_areas(vertices, faces), expected, rtol=1e-14, atol=0)
