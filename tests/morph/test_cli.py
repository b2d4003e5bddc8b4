"""``pmt-lab morph``: bad input exits 2 with a message naming the problem; a design gives
the JSON contract."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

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


def test_morph_keeps_its_prediction_on_the_stored_design(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sqlalchemy import select

    from pmt_lab.db import open_database
    from pmt_lab.db.models import Design, Event

    url = f"sqlite:///{tmp_path / 'station.db'}"
    out = tmp_path / "d"
    args = ["design", "dome", "--rings", "1", "--diagonal", "36", "--out", str(out)]
    assert main([*args, "--db", url, "--store", "--json"]) == 0
    design_id = json.loads(capsys.readouterr().out)["design_id"]
    morph = ["morph", str(out), "--resolution", "2.2", "--db", url, "--json"]
    assert main(morph) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["prediction_stored"] is True and summary["design_id"] == design_id
    from pmt_lab.config import load_settings

    db = open_database(load_settings(None, {"database.url": url}).settings)
    try:
        with db.read() as session:
            row = session.get(Design, design_id)
            assert row is not None
            assert row.predicted_deviation_pct == pytest.approx(summary["mean_deviation_pct"])
            kinds = [e.kind for e in session.scalars(select(Event))]
            assert "design.predicted" in kinds
    finally:
        db.dispose()
    # an edited design.json is another design: nothing is kept, and the JSON says why
    report = json.loads((out / "design.json").read_text(encoding="utf-8"))
    report["note"] = "edited"
    (out / "design.json").write_text(json.dumps(report), encoding="utf-8")
    assert main(morph) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["prediction_stored"] is False
    assert "matches no design stored" in summary["store_note"]
    assert main([*morph, "--no-store"]) == 0
    assert json.loads(capsys.readouterr().out)["store_note"] == "--no-store"


@pytest.mark.timeout(300)  # one small forward model: minutes on a loaded machine
def test_design_optimize_writes_and_stores_its_prediction(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pmt_lab.config import load_settings
    from pmt_lab.db import open_database
    from pmt_lab.db.models import Design

    url = f"sqlite:///{tmp_path / 'station.db'}"
    out = tmp_path / "d"
    args = ["design", "dome", "--rings", "1", "--diagonal", "36", "--out", str(out)]
    budget = ["--optimize", "--max-iterations", "0", "--morph-resolution", "2.2"]
    extra = [*budget, "--db", url, "--store", "--json"]
    assert main([*args, *extra]) == 0
    captured = capsys.readouterr()
    assert "iteration 0: objective" in captured.err  # a progress line per iteration
    summary = json.loads(captured.out)
    prediction = summary["prediction"]
    for key in ("mean_deviation_pct", "max_deviation_pct", "star_flips", "stability_margin"):
        assert prediction[key] is not None
    assert prediction["resolution"] == 2.2
    optimization = summary["optimization"]
    assert optimization["iterations"] == 0 and optimization["history"][0]["iteration"] == 0
    assert prediction["stability_margin"] > 0
    report = json.loads((out / "design.json").read_text(encoding="utf-8"))
    assert report["prediction"] == prediction
    assert report["optimization"]["history"] == optimization["history"]
    assert (out / "optimization.png").stat().st_size > 0
    assert (out / "prediction.png").stat().st_size > 0
    db = open_database(load_settings(None, {"database.url": url}).settings)
    try:
        with db.read() as session:
            row = session.get(Design, summary["design_id"])
            assert row is not None
            assert row.predicted_deviation_pct == pytest.approx(prediction["mean_deviation_pct"])
    finally:
        db.dispose()


def test_design_correct_is_an_alias_of_optimize(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from pmt_lab.errors import BadInputError

    seen: list[Any] = []

    def stop(design: Any, options: Any, **kwargs: Any) -> Any:
        seen.append(options)
        raise BadInputError("stopped by the test")

    monkeypatch.setattr("pmt_lab.morph.optimize.optimize", stop)
    args = ["design", "dome", "--rings", "1", "--diagonal", "36", "--out", str(tmp_path / "d")]
    assert main([*args, "--correct", "3", "--morph-resolution", "2.2"]) == 2
    assert "alias of --optimize --max-iterations 3" in capsys.readouterr().err
    assert seen[0].iterations == 3 and seen[0].resolution == 2.2


def test_design_optimize_refuses_a_bad_budget_before_designing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d"
    assert main(["design", "dome", "--optimize", "--max-seconds", "-1", "--out", str(out)]) == 2
    assert "--max-seconds must be > 0" in capsys.readouterr().err
    assert not out.exists()
