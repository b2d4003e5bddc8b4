"""``pmt-lab evaluate``: the CLI contract (exit codes, one JSON object, stderr)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from pmt_lab.cli import main
from pmt_lab.evaluation import synthetic
from pmt_lab.evaluation.registration import Pose


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path]:
    target = synthetic.spherical_cap(20.0, 8.0, spacing=1.2)
    shape = np.array(target.vertices)
    shape[:, 2] *= 0.95
    pose = Pose(Rotation.from_rotvec([0.3, -0.5, 1.2]).as_matrix(), np.array([5.0, 2.0, -9.0]))
    scan = trimesh.Trimesh(pose.apply(shape), target.faces, process=False)
    scan_path, target_path = tmp_path / "scan.stl", tmp_path / "dome.ply"
    scan.export(str(scan_path))
    target.export(str(target_path))
    return scan_path, target_path


def test_json_contract(files: tuple[Path, Path], tmp_path: Path, capsys) -> None:
    scan, target = files
    code = main(["evaluate", str(scan), str(target), "--out", str(tmp_path / "o"), "--json"])
    captured = capsys.readouterr()
    assert code == 0
    payload = json.loads(captured.out)  # stdout is exactly one JSON object
    for key in (
        "diagonal_mm",
        "mean_deviation_mm",
        "mean_deviation_pct",
        "max_deviation_mm",
        "max_deviation_pct",
        "rms_deviation_mm",
        "pose",
        "shells",
        "files",
    ):
        assert key in payload
    assert np.array(payload["pose"]["rotation"]).shape == (3, 3)
    assert len(payload["pose"]["translation"]) == 3
    assert set(payload["shells"][0]) >= {"from_mm", "to_mm", "n", "mean_deviation_pct"}
    assert payload["mean_deviation_pct"] == pytest.approx(
        100 * payload["mean_deviation_mm"] / payload["diagonal_mm"]
    )
    assert all(Path(p).exists() for p in payload["files"].values())
    assert payload["pose_check"] is None
    assert "evaluating" in captured.err


def test_text_summary_and_verify_pose(files: tuple[Path, Path], tmp_path: Path, capsys) -> None:
    scan, target = files
    code = main(["evaluate", str(scan), str(target), "--out", str(tmp_path / "o"), "--verify-pose"])
    out = capsys.readouterr().out
    assert code == 0
    assert "mean" in out and "hypotheses" in out and "edge shells" in out
    assert "pose check (differential evolution): agrees" in out


def _text(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _bytes(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda d: d / "missing.stl", "does not exist"),
        (lambda d: _text(d / "notes.stl", "solid nonsense\nfoo\n"), "is not an STL mesh"),
        (lambda d: _bytes(d / "noise.stl", bytes(range(256)) * 3), "scan file"),
    ],
)
def test_bad_scan_exits_2_with_a_message(files, tmp_path: Path, capsys, make, message) -> None:
    _, target = files
    bad = make(tmp_path)
    code = main(["evaluate", str(bad), str(target), "--json"])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == ""
    assert message in captured.err


def test_scan_in_metres_exits_2(files, tmp_path: Path, capsys) -> None:
    scan, target = files
    metres = trimesh.load_mesh(str(scan))
    metres.vertices = metres.vertices * 0.001
    path = tmp_path / "metres.stl"
    metres.export(str(path))
    assert main(["evaluate", str(path), str(target)]) == 2
    assert "looks like metres" in capsys.readouterr().err


def test_builtin_target_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A scan of the built-in dome, moved rigidly, evaluates against ``dome`` by name."""
    import json

    import numpy as np
    import trimesh

    from pmt_lab.cli import main
    from pmt_lab.design.targets import builtin_target

    dome = builtin_target("dome")
    moved = trimesh.Trimesh(dome.vertices, dome.faces, process=False)
    moved.apply_transform(trimesh.transformations.rotation_matrix(0.3, [0, 0, 1]))  # type: ignore[no-untyped-call]
    moved.apply_translation([5.0, -2.0, 1.0])
    scan = tmp_path / "scan.stl"
    moved.export(scan)
    assert main(["evaluate", str(scan), "dome", "--out", str(tmp_path / "out"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mean_deviation_mm"] < 1e-3
    assert out["diagonal_mm"] == pytest.approx(dome.diagonal, rel=1e-6)
    assert np.allclose(
        np.asarray(out["pose"]["rotation"]) @ np.asarray(out["pose"]["rotation"]).T,
        np.eye(3),
        atol=1e-9,
    )
