"""``evaluate --sample`` stores with the sample; ``report sample`` draws its Figure-3 page."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from pmt_lab.cli import main
from pmt_lab.config import load_settings
from pmt_lab.db import Database, open_database
from pmt_lab.db.models import Evaluation, Event, Sample, Scan
from pmt_lab.design.targets import builtin_target
from pmt_lab.simulators.scanner import scan_surface, write_stl


@pytest.fixture
def url(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'lab.sqlite'}"
    assert main(["batches", "create", "PF-1", "--db", url]) == 0
    assert main(["samples", "create", "--batch", "PF-1", "S-01", "S-02", "--db", url]) == 0
    return url


@pytest.fixture
def scan_file(tmp_path: Path) -> Path:
    dome = builtin_target("dome")
    v = dome.vertices.copy()
    v[:, 2] *= 0.97  # a film slightly flatter than its target
    scan = scan_surface(v, dome.faces, seed=5, spacing_mm=0.6)
    return write_stl(scan, tmp_path / "film.stl")


def _db(url: str) -> Database:
    return open_database(load_settings(None, {"database.url": url}).settings)


def test_evaluate_stores_scan_and_evaluation_with_the_sample(
    url: str, scan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ev"
    code = main(
        ["evaluate", str(scan_file), "dome", "--sample", "S-01", "--db", url, "--out", str(out)]
        + ["--json"]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    payload = json.loads(captured.out)
    assert payload["sample"] == "S-01"
    db = _db(url)
    with db.read() as session:
        scan = session.get(Scan, payload["scan_id"])
        evaluation = session.get(Evaluation, payload["evaluation_id"])
        sample = session.scalars(select(Sample).where(Sample.label == "S-01")).one()
        assert scan is not None and evaluation is not None
        assert scan.sample_id == sample.id and evaluation.scan_id == scan.id
        assert evaluation.mean_deviation_mm == pytest.approx(payload["mean_deviation_mm"])
        assert db.store.read_bytes(scan.file_sha256) == scan_file.read_bytes()
        assert set(evaluation.files) == set(payload["files"])
        assert all(h in db.store for h in evaluation.files.values())
        kinds = session.scalars(select(Event.kind).where(Event.sample_id == sample.id)).all()
        assert "evaluation.stored" in kinds
    db.dispose()
    assert "stored scan" in captured.err


def test_unknown_sample_is_bad_input_before_any_work(
    url: str, scan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ev"
    code = main(["evaluate", str(scan_file), "dome", "--sample", "NOPE", "--db", url])
    code_out = main(
        ["evaluate", str(scan_file), "dome", "--sample", "NOPE", "--db", url, "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 2 and code_out == 2
    assert "no sample 'NOPE'" in err
    assert not out.exists()


def test_report_sample_page_png_pdf_and_json(
    url: str, scan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ev = ["--out", str(tmp_path / "ev")]
    assert main(["evaluate", str(scan_file), "dome", "--sample", "S-01", "--db", url, *ev]) == 0
    capsys.readouterr()
    out = tmp_path / "page"
    assert main(["report", "sample", "S-01", "--db", url, "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    payload = json.loads(captured.out)
    files = payload["files"]
    assert Path(files["png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert Path(files["pdf"]).read_bytes()[:5] == b"%PDF-"
    assert Path(files["evaluation_ply"]).exists() and Path(files["evaluation_shells_png"]).exists()
    # The page re-measures the stored scan in the stored pose: the same numbers.
    redrawn = json.loads(Path(files["evaluation_json"]).read_text())
    e = payload["evaluation"]
    assert redrawn["mean_deviation_mm"] == pytest.approx(e["mean_deviation_mm"], rel=1e-9)
    assert np.allclose(redrawn["pose"]["rotation"], e["pose"]["rotation"])
    assert payload["design"] is None and payload["scans"] == 1
    assert payload["scan"]["file_name"] == "film.stl"
    # Text summary (and the id instead of the label).
    by_id = str(payload["sample_id"])
    assert main(["report", "sample", by_id, "--db", url, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "evaluation" in text and "mean" in text and "design      none stored" in text


def test_report_sample_without_a_scan_is_exit_2(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "page"
    assert main(["report", "sample", "S-02", "--db", url, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "sample S-02 has no scan yet" in err and "pmt-lab evaluate" in err
    assert not out.exists()
    assert main(["report", "sample", "S-99", "--db", url]) == 2
    assert "no sample 'S-99'" in capsys.readouterr().err
    assert main(["report", "sample", "S-02", "--evaluation", "7", "--db", url]) == 2
    assert "no evaluation 7" in capsys.readouterr().err


def test_report_sample_shows_the_stored_design(
    url: str, scan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    design = ["design", "dome", "--rings", "2", "--sample", "S-01", "--db", url]
    assert main([*design, "--out", str(tmp_path / "d")]) == 0
    ev = ["--out", str(tmp_path / "ev")]
    assert main(["evaluate", str(scan_file), "dome", "--sample", "S-01", "--db", url, *ev]) == 0
    capsys.readouterr()
    out = tmp_path / "page"
    assert main(["report", "sample", "S-01", "--db", url, "--out", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["design"]["target"] == "dome" and payload["design"]["perimeter"] == "none"
    assert payload["design"]["shrink_ratios"]["source"] == "paper"
    assert set(payload["design"]["files"]) >= {"png", "fold"}
    assert Path(payload["files"]["png"]).stat().st_size > 10_000


def test_report_sample_with_a_lost_stored_scan_is_a_work_failure(
    url: str, scan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ev = ["--out", str(tmp_path / "ev"), "--json"]
    assert main(["evaluate", str(scan_file), "dome", "--sample", "S-01", "--db", url, *ev]) == 0
    scan_id = json.loads(capsys.readouterr().out)["scan_id"]
    db = _db(url)
    with db.read() as session:
        scan = session.get(Scan, scan_id)
        assert scan is not None
        db.store.path(scan.file_sha256).unlink()  # the file store lost the scan
    db.dispose()
    out = tmp_path / "page"
    assert main(["report", "sample", "S-01", "--db", url, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"file {scan.file_sha256} is missing from the store" in err
    assert not out.exists()
