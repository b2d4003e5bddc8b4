"""``pmt-lab morph``: bad input exits 2 with a message naming the problem; a design gives
the JSON contract."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pmt_lab.cli import main


def test_missing_dir_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["morph", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_not_a_design_dir_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["morph", str(tmp_path)]) == 2
    assert "design.json is missing" in capsys.readouterr().err


def test_corrupt_design_json_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "design.json").write_text("{not json", encoding="utf-8")
    (tmp_path / "design.fold").write_text("{}", encoding="utf-8")
    assert main(["morph", str(tmp_path)]) == 2
    assert "corrupt design report" in capsys.readouterr().err


def test_corrupt_fold_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report = {
        "shrink_ratios": {"rod": 0.963, "membrane": 0.644},
        "printer": {"pitch": 0.035},
        "parameters": {"rod_width_mm": 0.25},
        "target": {"name": "dome"},
    }
    (tmp_path / "design.json").write_text(json.dumps(report), encoding="utf-8")
    (tmp_path / "design.fold").write_text(json.dumps({"vertices_coords": []}), encoding="utf-8")
    assert main(["morph", str(tmp_path)]) == 2
    assert "corrupt FOLD" in capsys.readouterr().err


def test_design_correct_out_of_range_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["design", "dome", "--correct", "99", "--out", str(tmp_path / "d")]) == 2
    assert "--correct must be in 1..20" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_design_correct_bad_resolution_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["design", "dome", "--correct", "1", "--morph-resolution", "huge"]
    assert main([*args, "--out", str(tmp_path / "d")]) == 2
    assert "resolution" in capsys.readouterr().err


def test_morph_json_carries_the_contract_keys_and_the_factorisation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d"
    args = ["design", "dome", "--rings", "1", "--diagonal", "36", "--out", str(out)]
    assert main([*args, "--no-store"]) == 0
    capsys.readouterr()
    assert main(["morph", str(out), "--resolution", "2.2", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in (
        "mean_deviation_pct",
        "max_deviation_pct",
        "star_flips",
        "stars",
        "mirror_branch",
        "converged",
        "iterations",
        "residual_n",
        "energy_nmm",
        "max_rod_strain",
        "membrane_stretch",
        "mesh",
        "files",
        "seconds",
    ):
        assert key in summary, key
    assert summary["converged"] is True
    assert summary["linear_solver"] in ("cholmod", "superlu")
    assert Path(summary["files"]["stl"]).is_file()
