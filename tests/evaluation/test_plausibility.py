"""``evaluate`` refuses what cannot be a scan of a film of this target, and holds target
files to what ``design`` accepts (each case was scored, and stored, before)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import trimesh

from pmt_lab.cli import main
from pmt_lab.design.targets import builtin_target
from pmt_lab.evaluation import synthetic


def _builtin_scan(name: str, path: Path) -> Path:
    target = builtin_target(name)
    mesh = trimesh.Trimesh(target.vertices, target.faces, process=False).subdivide().subdivide()
    mesh.export(str(path))
    return path


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_one_triangle_is_not_a_scan(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """It scored 1.075 mm (1.79 %) against the dome, better than the dry run's film."""
    path = tmp_path / "triangle.stl"
    trimesh.Trimesh([[0, 0, 0], [30, 0, 0], [0, 30, 0]], [[0, 1, 2]]).export(str(path))
    code, out, err = _run(["evaluate", str(path), "dome", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "3 vertices" in err and "is this a scan" in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_tetrahedron_is_not_a_scan_of_the_saddle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tetra = trimesh.creation.icosphere(subdivisions=3, radius=20.0)
    path = tmp_path / "ball.stl"
    tetra.export(str(path))
    code, _, err = _run(["evaluate", str(path), "saddle", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and ("area" in err or "covers" in err or "does not match" in err)


def test_a_dome_scan_is_not_a_scan_of_the_saddle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scan = _builtin_scan("dome", tmp_path / "dome-scan.stl")
    code, _, err = _run(["evaluate", str(scan), "saddle", "--out", str(tmp_path / "o")], capsys)
    assert code == 2, err
    assert "saddle-like" in err or "covers" in err or "does not match" in err


def test_a_good_scan_reports_its_coverage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scan = _builtin_scan("dome", tmp_path / "dome-scan.stl")
    code, out, err = _run(
        ["evaluate", str(scan), "dome", "--out", str(tmp_path / "o"), "--json"], capsys
    )
    assert code == 0, err
    payload = json.loads(out)
    assert payload["coverage"] == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize(
    ("kind", "expected"),
    [("two-pieces", "connected components"), ("closed", "closed surface")],
)
def test_targets_are_validated_as_design_does(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str, expected: str
) -> None:
    cap = synthetic.spherical_cap(20.0, 8.0, spacing=1.5)
    if kind == "two-pieces":
        other = cap.copy()
        other.apply_translation([60.0, 0.0, 0.0])
        target = trimesh.util.concatenate([cap, other])
    else:
        target = trimesh.creation.icosphere(subdivisions=3, radius=20.0)
    target_path = tmp_path / "target.ply"
    target.export(str(target_path))  # type: ignore[no-untyped-call]
    scan_path = tmp_path / "scan.stl"
    cap.export(str(scan_path))
    code, _, err = _run(
        ["evaluate", str(scan_path), str(target_path), "--out", str(tmp_path / "o")], capsys
    )
    assert code == 2 and expected in err, err
