"""What a new user reads when a scan or target is wrong: names, not placeholders.

Built-in targets are named in every message (never ``<mesh>``), a file that is not what
its suffix says is called so, and a mistyped built-in name gets a suggestion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pmt_lab.cli import main
from pmt_lab.design.targets import builtin_mesh, builtin_target, load_target
from pmt_lab.errors import BadInputError
from pmt_lab.evaluation import evaluate


def _dome_scan(tmp_path: Path, scale: float = 1.0) -> Path:
    dome = builtin_target("dome")
    path = tmp_path / "scan.stl"
    trimesh.Trimesh(dome.vertices * scale, dome.faces, process=False).export(str(path))
    return path


def test_a_builtin_target_is_named_in_the_report_and_the_messages(tmp_path: Path) -> None:
    assert builtin_mesh("dome").metadata["name"] == "dome (built-in)"
    result = evaluate(_dome_scan(tmp_path), builtin_mesh("dome"))
    assert result.target.source == "dome (built-in)"
    with pytest.raises(BadInputError) as info:  # far too small: the size check speaks
        evaluate(_dome_scan(tmp_path, 0.2), builtin_mesh("dome"))
    assert "dome (built-in)" in str(info.value) and "<mesh>" not in str(info.value)


def test_cli_names_the_builtin_target(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scan = _dome_scan(tmp_path, 0.2)
    assert main(["evaluate", str(scan), "dome", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "dome (built-in)" in err and "<mesh>" not in err and "Traceback" not in err


def test_garbage_stl_is_not_a_mesh_of_its_suffix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "garbage.stl"
    bad.write_bytes(b"hello, this is garbage!!!\n\n")
    assert bad.stat().st_size == 27
    assert main(["evaluate", str(bad), "dome", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "is not an STL mesh" in err and "27 bytes" in err
    noise = tmp_path / "noise.stl"
    noise.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 27, dtype=np.uint8)))
    assert main(["evaluate", str(noise), "dome", "--out", str(tmp_path / "o")]) == 2
    assert "is not an STL mesh" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("typed", "meant"), [("dom", "dome"), ("Dome", "dome"), ("sadle", "saddle")]
)
def test_near_misses_get_a_suggestion(
    typed: str, meant: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    scan = _dome_scan(tmp_path)
    assert main(["evaluate", str(scan), typed]) == 2
    err = capsys.readouterr().err
    assert f"did you mean {meant}?" in err
    assert "dome, saddle, gyroid" in err
    with pytest.raises(BadInputError, match=f"did you mean {meant}"):
        load_target(typed)  # the design command's path says the same


def test_no_suggestion_for_a_missing_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "film-07.stl"
    assert main(["evaluate", str(_dome_scan(tmp_path)), str(missing)]) == 2
    err = capsys.readouterr().err
    assert "no such mesh file" in err and "did you mean" not in err
