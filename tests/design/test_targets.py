"""Built-in targets and the validation of imported meshes (each failure names itself)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pmt_lab.design.geometry import boundary_loops, topology
from pmt_lab.design.targets import builtin_target, hex_disk, load_target, remesh
from pmt_lab.errors import BadInputError


@pytest.mark.parametrize(("name", "diagonal"), [("dome", 60.0), ("saddle", 57.0), ("gyroid", 60.0)])
def test_builtins_are_disks_of_the_paper_size(name: str, diagonal: float) -> None:
    target = builtin_target(name)
    assert target.diagonal == pytest.approx(diagonal)
    topo = topology(target.faces, len(target.vertices))
    assert len(boundary_loops(topo)) == 1
    assert len(target.vertices) - len(topo.edges) + len(target.faces) == 1


def test_builtin_curvature_signs() -> None:
    """Angle defect at the centre vertex: positive for the dome, negative for the others."""
    from pmt_lab.design.geometry import corner_angles

    for name, sign in (("dome", 1), ("saddle", -1), ("gyroid", -1)):
        target = builtin_target(name, rings=3)
        centre = int(np.argmin(np.linalg.norm(target.vertices[:, :2], axis=1)))
        angles, _ = corner_angles(target.vertices, target.faces)
        defect = 2 * np.pi - angles[target.faces == centre].sum()
        assert np.sign(defect) == sign, name


def _write(tmp_path: Path, vertices: np.ndarray, faces: np.ndarray, name: str) -> Path:
    path = tmp_path / name
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    return path


def _disk(scale: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = hex_disk(3)
    vertices = vertices * scale
    vertices[:, 2] = 0.02 * (vertices[:, 0] ** 2)
    return vertices, faces


def test_a_good_mesh_loads_from_each_format(tmp_path: Path) -> None:
    vertices, faces = _disk()
    for suffix in ("stl", "ply", "obj"):
        target = load_target(_write(tmp_path, vertices, faces, f"disk.{suffix}"))
        assert len(target.faces) == len(faces)
        assert target.diagonal == pytest.approx(np.linalg.norm(np.ptp(vertices, axis=0)))


def _expect(path: Path, fragment: str) -> None:
    with pytest.raises(BadInputError, match=fragment):
        load_target(path)


def test_open_shell_with_a_hole(tmp_path: Path) -> None:
    vertices, faces = _disk()
    centre = int(np.argmin(np.linalg.norm(vertices, axis=1)))
    holed = faces[~np.any(faces == centre, axis=1)]
    _expect(_write(tmp_path, vertices, holed, "holed.ply"), r"hole")


def test_two_components(tmp_path: Path) -> None:
    vertices, faces = _disk()
    both_v = np.vstack([vertices, vertices + [100.0, 0, 0]])
    both_f = np.vstack([faces, faces + len(vertices)])
    _expect(_write(tmp_path, both_v, both_f, "two.ply"), r"2 connected components")


def test_non_manifold_edge(tmp_path: Path) -> None:
    vertices, faces = _disk()
    a, b = faces[0, 0], faces[0, 1]
    fin = np.vstack([vertices, [[vertices[a, 0], vertices[a, 1], 10.0]]])
    _expect(
        _write(tmp_path, fin, np.vstack([faces, [[a, b, len(vertices)]]]), "fin.ply"),
        r"non-manifold",
    )


def test_zero_area_face(tmp_path: Path) -> None:
    vertices, faces = _disk()
    a, b, c = faces[0]
    vertices[c] = 0.5 * (vertices[a] + vertices[b])  # face 0 collapses onto its edge
    _expect(_write(tmp_path, vertices, faces, "flat.ply"), r"zero-area")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("suffix", ["stl", "ply", "obj"])
def test_non_finite_coordinates_are_named_not_called_zero_area(
    tmp_path: Path, suffix: str, bad: float
) -> None:
    vertices, faces = _disk()
    vertices[5, 2] = bad
    with np.errstate(invalid="ignore"):  # the STL writer's normals of an inf corner
        path = _write(tmp_path, vertices, faces, f"nan.{suffix}")
    expected = r"non-finite coordinates \(NaN/inf\) at vertex \d+ \(\d+ of "
    with pytest.raises(BadInputError, match=expected) as info:
        load_target(path)
    assert "zero-area" not in str(info.value)


def test_metres_instead_of_millimetres(tmp_path: Path) -> None:
    vertices, faces = _disk(scale=0.008)
    _expect(_write(tmp_path, vertices, faces, "metres.stl"), r"looks like metres")


def test_closed_surface(tmp_path: Path) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=20.0)
    _expect(_write(tmp_path, sphere.vertices, sphere.faces, "ball.stl"), r"closed surface")


def test_missing_and_unsupported_files(tmp_path: Path) -> None:
    _expect(tmp_path / "nope.stl", r"no such mesh file")
    other = tmp_path / "mesh.txt"
    other.write_text("hello")
    _expect(other, r"unsupported mesh format")


def test_generator_parameters_are_range_checked() -> None:
    with pytest.raises(BadInputError, match="half_angle_deg"):
        builtin_target("dome", half_angle_deg=95.0)
    with pytest.raises(BadInputError, match="no longer a graph"):
        builtin_target("gyroid", patch_radius=0.35)
    with pytest.raises(BadInputError, match="unknown built-in"):
        builtin_target("torus")


def test_remesh_subdivides_to_the_edge_length() -> None:
    target = builtin_target("saddle", rings=2)
    fine = remesh(target, 0.6 * target.mean_edge)
    assert len(fine.faces) > len(target.faces)
    topo = topology(fine.faces, len(fine.vertices))
    lengths = np.linalg.norm(np.diff(fine.vertices[topo.edges], axis=1)[:, 0], axis=1)
    assert lengths.max() <= 0.6 * target.mean_edge + 1e-9
