"""``pmt-lab calibrate model`` and ``printer coupon-plate``: the plate's files, and bad
coupon input refused with the coupon named and nothing stored."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import trimesh
from sqlalchemy import func, select

from pmt_lab.cli import main
from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Event, ModelCalibration, Scan


@pytest.fixture()
def url(tmp_path: Path) -> str:
    db_url = f"sqlite:///{tmp_path / 'lab.sqlite'}"
    assert main(["batches", "create", "PF-1", "--db", db_url]) == 0
    assert main(["samples", "create", "--batch", "PF-1", "--count", "1", "--db", db_url]) == 0
    return db_url


def _nothing_stored(db_url: str) -> None:
    db = open_database(load_settings(overrides={"database.url": db_url}).settings)
    try:
        with db.read() as session:
            assert session.scalar(select(func.count()).select_from(ModelCalibration)) == 0
            assert session.scalar(select(func.count()).select_from(Scan)) == 0
            kinds = set(session.scalars(select(Event.kind)))
            assert "coupon.scanned" not in kinds and "model.calibrated" not in kinds
    finally:
        db.dispose()


def _sample(db_url: str) -> str:
    db = open_database(load_settings(overrides={"database.url": db_url}).settings)
    try:
        with db.read() as session:
            from pmt_lab.db.models import Sample

            return str(session.scalars(select(Sample.label)).one())
    finally:
        db.dispose()


def test_coupon_plate_writes_job_png_layout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["printer", "coupon-plate", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    names = [c["name"] for c in out["coupons"]]
    assert names == ["strip-1", "strip-2", "strip-3", "disk", "star"]
    for key in ("png", "job", "instructions", "layout"):
        assert Path(out["files"][key]).is_file()
    layout = json.loads(Path(out["files"]["layout"]).read_text(encoding="utf-8"))
    assert [c["label"] for c in layout["coupons"]] == [1, 2, 3, 4, 5]


def test_help_explains_the_coupon_plate(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["calibrate", "model", "--help"])
    text = capsys.readouterr().out
    assert "coupon plate" in text and "strip-1" in text and "membrane_relaxation" in text


def test_missing_coupon_is_refused(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sample = _sample(url)
    argv = ["calibrate", "model", "--sample", sample, "--db", url, "--out", str(tmp_path)]
    assert main(argv) == 2
    assert "no coupon scans" in capsys.readouterr().err
    stl = tmp_path / "strip.stl"
    trimesh.creation.icosphere(subdivisions=2).export(stl)
    assert main([*argv, "--scan", f"strip-1={stl}"]) == 2
    err = capsys.readouterr().err
    assert "coupon strip-2: no scan" in err
    _nothing_stored(url)


def test_unreadable_and_unknown_scans_are_refused(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sample = _sample(url)
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"solid nothing here\n")
    argv = ["calibrate", "model", "--sample", sample, "--db", url, "--coupons", "disk"]
    assert main([*argv, "--scan", f"disk={bad}"]) == 2
    err = capsys.readouterr().err
    assert "coupon disk: unreadable scan mesh" in err or "coupon disk: the scan bad.stl has" in err
    assert main([*argv, "--scan", f"dome={bad}"]) == 2
    assert "unknown coupon 'dome'" in capsys.readouterr().err
    assert main([*argv, "--scan", f"disk={tmp_path / 'missing.stl'}"]) == 2
    assert "coupon disk: no file" in capsys.readouterr().err
    _nothing_stored(url)
