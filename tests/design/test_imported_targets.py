"""Targets a user brings: surfaces made here from formulas, written as STL/OBJ, resampled
into the tessellation's cells and designed (or refused with what to change)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh

from pmt_lab.cli import main
from pmt_lab.design.geometry import boundary_loops, corner_angles, topology
from pmt_lab.design.intake import TargetRequest, prepare_target, rings_for
from pmt_lab.design.resample import DEFAULT_CELL_SIZE_MM, resample_target
from pmt_lab.design.targets import Target, validate
from pmt_lab.errors import BadInputError

Height = Callable[[np.ndarray, np.ndarray], np.ndarray]


def grid(
    n: int, half: float, height: Height, circle: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """A square (or disk-cut) grid of right triangles over [-half, half]², z = height."""
    xs = np.linspace(-half, half, n + 1)
    x, y = (a.ravel() for a in np.meshgrid(xs, xs))
    vertices = np.column_stack([x, y, height(x, y)])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    if circle:
        centre = vertices[faces].mean(axis=1)
        faces = faces[np.hypot(centre[:, 0], centre[:, 1]) < half]
        used, inverse = np.unique(faces, return_inverse=True)
        vertices, faces = vertices[used], inverse.reshape(-1, 3)
    return vertices, faces


def _grid_surface(n: int, half: float, height: Height, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """z of :func:`grid`'s piecewise-linear surface at (x, y) (cells split along a -> c)."""
    step = 2.0 * half / n
    u, v = (x + half) / step, (y + half) / step
    i = np.clip(np.floor(u), 0, n - 1)
    j = np.clip(np.floor(v), 0, n - 1)
    fu, fv = u - i, v - j

    def corner(di: int, dj: int) -> np.ndarray:
        return height(-half + (i + di) * step, -half + (j + dj) * step)

    lower = fu >= fv  # triangle (a, b, c): a + fu (b - a) + fv (c - b)
    z_lower = corner(0, 0) + fu * (corner(1, 0) - corner(0, 0)) + fv * (corner(1, 1) - corner(1, 0))
    z_upper = corner(0, 0) + fv * (corner(0, 1) - corner(0, 0)) + fu * (corner(1, 1) - corner(0, 1))
    return np.asarray(np.where(lower, z_lower, z_upper))


def bowl(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.asarray(-(x**2 + y**2) / 60.0)  # K > 0


def saddle(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.asarray((x**2 - y**2) / 50.0)  # K < 0


def waves(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.asarray(6.0 * np.sin(x / 8.0) * np.cos(y / 9.0))  # K changes sign


SHAPES: dict[str, tuple[int, float, Height, bool]] = {
    "bowl-72-faces": (6, 20.5, bowl, False),  # the coarse grid STL
    "bowl-3042-faces": (39, 20.5, bowl, False),  # about what a CAD export holds
    "saddle-right-triangles": (12, 20.0, saddle, False),
    "waves-mixed-curvature": (30, 20.0, waves, False),
    "dense-disk-50k": (180, 22.0, bowl, True),  # ~50 000 faces, a staircase outline
}


def _target(name: str) -> Target:
    n, half, height, circle = SHAPES[name]
    vertices, faces = grid(n, half, height, circle)
    validate(vertices, faces, name)
    return Target(name, vertices, faces)


@pytest.mark.parametrize("name", list(SHAPES))
def test_resampling_makes_near_equilateral_cells_on_the_surface(name: str) -> None:
    source = _target(name)
    n, half, height, circle = SHAPES[name]
    target = resample_target(source)
    area = 0.5 * np.linalg.norm(
        np.cross(
            target.vertices[target.faces[:, 1]] - target.vertices[target.faces[:, 0]],
            target.vertices[target.faces[:, 2]] - target.vertices[target.faces[:, 0]],
        ),
        axis=1,
    )
    # the paper's cell: about as many cells as equilateral triangles of that size cover
    expected = area.sum() / (np.sqrt(3.0) / 4.0 * DEFAULT_CELL_SIZE_MM**2)
    assert 0.75 * expected < len(target.faces) < 1.3 * expected
    angles, _ = corner_angles(target.vertices, target.faces)
    assert np.degrees(angles.min()) > 15.0
    lengths = np.linalg.norm(
        target.vertices[target.faces] - np.roll(target.vertices[target.faces], 1, axis=1), axis=2
    )
    assert lengths.std() / lengths.mean() < 0.2
    # every new vertex lies on the input's piecewise-linear surface
    x, y, z = target.vertices.T
    assert np.max(np.abs(z - _grid_surface(n, half, height, x, y))) < 1e-9 * half
    # the outline stays the outline: boundary points on the input's boundary
    loop = boundary_loops(topology(target.faces, len(target.vertices)))[0]
    edge = np.maximum(np.abs(x[loop]), np.abs(y[loop])) if not circle else np.hypot(x, y)[loop]
    assert np.max(np.abs(edge - half)) < (0.01 if not circle else 2.2 * half / n)
    if not circle:  # the four corners of the square are kept exactly
        corners = {(sx * half, sy * half) for sx in (-1, 1) for sy in (-1, 1)}
        kept = {(round(float(x[v]), 6), round(float(y[v]), 6)) for v in loop}
        assert corners <= kept
        assert target.parameters["corners_kept"] == 4
    assert target.parameters["input_faces"] == len(source.faces)


def test_resampling_refuses_an_impossible_cell_size() -> None:
    with pytest.raises(BadInputError, match="--cell-size MM or --cells N"):
        resample_target(_target("bowl-72-faces"), cell_size=0.1)
    with pytest.raises(BadInputError, match="--cells must be in"):
        resample_target(_target("bowl-72-faces"), cells=2)


def test_requests_check_their_options() -> None:
    with pytest.raises(BadInputError, match="not both"):
        TargetRequest("dome", rings=3, cells=50)
    with pytest.raises(BadInputError, match="for a mesh file use"):
        TargetRequest("patch.stl", rings=3)
    with pytest.raises(BadInputError, match="give one of them"):
        TargetRequest("patch.stl", keep_mesh=True, cell_size=5.0)
    assert rings_for(60.0, None, DEFAULT_CELL_SIZE_MM) == 4
    assert rings_for(60.0, 96, None) == 4
    target, source = prepare_target(TargetRequest("dome", cells=24))
    assert len(target.faces) == 24 and source is None


def _write(tmp_path: Path, name: str, suffix: str = "stl", scale: float = 1.0) -> Path:
    target = _target(name)
    path = tmp_path / f"{name}.{suffix}"
    trimesh.Trimesh(target.vertices * scale, target.faces, process=False).export(path)
    return path


def _quads(tmp_path: Path) -> Path:
    """An OBJ of quads (and one pentagon at a corner) over a waved square."""
    n, half = 8, 20.0
    xs = np.linspace(-half, half, n + 1)
    lines = [f"v {x} {y} {float(waves(np.array(x), np.array(y)))}" for y in xs for x in xs]
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i + 1
            lines.append(f"f {a} {a + 1} {a + n + 2} {a + n + 1}")
    path = tmp_path / "quads.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


def _design(tmp_path: Path, mesh: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> dict:
    args = ["design", str(mesh), "--out", str(tmp_path / "out"), "--no-store", "--json"]
    code = main([*args, *extra])
    out, err = capsys.readouterr()
    assert code in (0, 1), err
    if code == 1:  # refused: the message must say what to change
        assert "What to change" in err, err
        return {}
    payload: dict = json.loads(out)
    assert "resampled" in err and "design:" in err  # a progress line for every stage
    return payload


@pytest.mark.parametrize(
    ("name", "extra"),
    [("bowl-72-faces", ()), ("saddle-right-triangles", ("--cells", "60"))],
)
def test_imported_grids_are_designed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, extra: tuple[str, ...]
) -> None:
    payload = _design(tmp_path, _write(tmp_path, name), capsys, *extra)
    assert payload, "expected a design"
    assert payload["solver"]["developability_residual_rad"] < 1e-9
    assert payload["budget_ok"]
    report = json.loads(Path(payload["files"]["report"]).read_text())
    assert report["target"]["parameters"]["input_faces"] == len(_target(name).faces)


def test_quads_are_triangulated_and_designed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    payload = _design(tmp_path, _quads(tmp_path), capsys, "--cells", "50")
    assert payload, "expected a design"
    assert payload["target"] == "quads.obj"


def test_a_mesh_in_metres_is_refused_with_the_scale(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mesh = _write(tmp_path, "bowl-72-faces", scale=0.001)
    code = main(["design", str(mesh), "--out", str(tmp_path / "out"), "--no-store"])
    assert code == 2
    assert "looks like metres" in capsys.readouterr().err


def test_keep_mesh_designs_on_the_files_triangles(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pmt_lab.design.targets import hex_disk

    vertices, faces = hex_disk(2)
    vertices = vertices * 9.0
    vertices[:, 2] = 0.03 * vertices[:, 0] ** 2 / 9.0
    path = tmp_path / "hex.stl"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    code = main(["design", str(path), "--keep-mesh", "--out", str(tmp_path / "o"), "--json"])
    assert code == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["cells"] == len(faces)
