"""Storing designs (by default in a configured database, ``--no-store``, ``--store``,
``--sample``) and shrink ratios from the database's calibration."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from pmt_lab.cli import main
from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Design, Event, Sample
from pmt_lab.reports.calibration import ratios_from_table2
from pmt_lab.reports.tables import Summary, Table2

SMALL = ["--rings", "2"]


@pytest.fixture
def url(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'lab.sqlite'}"
    assert main(["batches", "create", "PF-1", "--db", url]) == 0
    assert main(["samples", "create", "--batch", "PF-1", "--count", "4", "--db", url]) == 0
    return url


def _calibrate(tmp_path: Path, url: str, rod: float, membrane: float, n: int = 4) -> None:
    """Measure n coupons through steps 1, 2 and 6 with the given shrinkage ratios."""
    lines = ["sample,step,region,quantity,value,unit"]
    for i in range(1, n + 1):
        label = f"PF-1-{i:02d}"
        jitter = 0.002 * (i - (n + 1) / 2)
        for region, ratio in (("irr", rod + jitter), ("non", membrane - jitter)):
            lines += [
                f"{label},1,{region},length,20.0,mm",
                f"{label},2,{region},length,34.0,mm",
                f"{label},6,{region},length,{34.0 * ratio:.4f},mm",
            ]
    path = tmp_path / "coupons.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert main(["measurements", "import", str(path), "--db", url]) == 0


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, Any], str]:
    code = main(["design", *args, "--json"])
    captured = capsys.readouterr()
    return code, (json.loads(captured.out) if code == 0 else {}), captured.err


def test_design_is_stored_and_attached_to_the_sample(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d"
    code, payload, err = _run(
        ["dome", *SMALL, "--sample", "PF-1-02", "--db", url, "--out", str(out)], capsys
    )
    assert code == 0, err
    for key in ("target", "perimeter", "printer", "pattern_size_mm", "solver", "files"):
        assert key in payload  # the contract's keys stay
    assert payload["sample"] == "PF-1-02" and isinstance(payload["design_id"], int)
    assert payload["shrink_ratios"]["source"] == "paper"  # no coupons measured yet
    assert "0 specimens" in payload["shrink_ratios"]["note"]
    db = open_database(load_settings(None, {"database.url": url}).settings)
    with db.read() as session:
        design = session.get(Design, payload["design_id"])
        sample = session.scalars(select(Sample).where(Sample.label == "PF-1-02")).one()
        assert design is not None and sample.design_id == design.id
        assert set(design.files) == {"png", "fold", "svg", "job", "report"}
        for role, path in payload["files"].items():
            assert db.store.read_bytes(design.files[role]) == Path(path).read_bytes()
        assert design.target_mesh_hash is not None and design.target_mesh_hash in db.store
        assert design.shrink_ratios["rod"] == 0.963
        assert design.parameters["perimeter"] == "none"
        kinds = session.scalars(select(Event.kind).where(Event.sample_id == sample.id)).all()
        assert "design.attached" in kinds
    db.dispose()


def test_unknown_sample_is_exit_2_before_designing(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d"
    code, _, err = _run(["dome", *SMALL, "--sample", "X-1", "--db", url, "--out", str(out)], capsys)
    assert code == 2 and "no sample 'X-1'" in err
    assert not out.exists()


def test_ratios_come_from_the_calibration_and_can_be_forced_to_the_paper(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _calibrate(tmp_path, url, rod=0.95, membrane=0.66)
    capsys.readouterr()
    code, cal, err = _run(["saddle", *SMALL, "--db", url, "--out", str(tmp_path / "c")], capsys)
    assert code == 0, err
    ratios = cal["shrink_ratios"]
    assert ratios["source"] == "calibration"
    assert ratios["rod"] == pytest.approx(0.95, abs=1e-4)
    assert ratios["membrane"] == pytest.approx(0.66, abs=1e-4)
    assert ratios["swelling"] == pytest.approx(1.7, abs=1e-4)
    assert "n = 4" in ratios["note"] and "lab.sqlite" in ratios["note"]
    report = json.loads(Path(cal["files"]["report"]).read_text())
    assert report["shrink_ratios"] == ratios  # recorded with the design
    assert isinstance(cal["design_id"], int) and cal["stored"]  # a configured database
    code, paper, _ = _run(
        ["saddle", *SMALL, "--db", url, "--ratios", "paper", "--no-store"]
        + ["--out", str(tmp_path / "p")],
        capsys,
    )
    assert code == 0
    assert paper["shrink_ratios"]["source"] == "paper"
    assert "forced" in paper["shrink_ratios"]["note"]
    assert paper["shrink_ratios"]["rod"] == 0.963
    # The LCD pattern is drawn at design length / r: a different r gives a different size.
    assert cal["pattern_size_mm"] != pytest.approx(paper["pattern_size_mm"], rel=1e-6)
    code, stored, _ = _run(
        ["saddle", *SMALL, "--db", url, "--store", "--out", str(tmp_path / "s")], capsys
    )
    assert code == 0 and isinstance(stored["design_id"], int) and stored["sample"] is None


def test_calibration_demanded_but_missing_is_exit_2(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _calibrate(tmp_path, url, rod=0.95, membrane=0.66, n=2)
    capsys.readouterr()
    out = tmp_path / "d"
    code, _, err = _run(
        ["dome", *SMALL, "--db", url, "--ratios", "calibration", "--out", str(out)], capsys
    )
    assert code == 2 and "2 specimens" in err and "needs 3" in err
    assert not out.exists()
    code, auto, _ = _run(["dome", *SMALL, "--db", url, "--out", str(out)], capsys)
    assert code == 0 and auto["shrink_ratios"]["source"] == "paper"
    missing = f"sqlite:///{tmp_path / 'none.sqlite'}"
    code, _, err = _run(["dome", *SMALL, "--db", missing, "--ratios", "calibration"], capsys)
    assert code == 2 and "no database" in err


def test_without_a_database_the_paper_is_used_and_no_file_is_created(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "none.sqlite"
    code, payload, _ = _run(
        ["dome", *SMALL, "--db", f"sqlite:///{missing}", "--out", str(tmp_path / "d")], capsys
    )
    assert code == 0
    assert payload["shrink_ratios"]["source"] == "paper"
    assert "no database" in payload["shrink_ratios"]["note"]
    assert payload["design_id"] is None and payload["stored"] is False
    assert payload["store_note"].startswith("no database at")
    assert not missing.exists()


def _designs(url: str) -> list[Design]:
    db = open_database(load_settings(None, {"database.url": url}).settings)
    try:
        with db.read() as session:
            return list(session.scalars(select(Design)).all())
    finally:
        db.dispose()


def test_a_configured_database_stores_the_design_by_default(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d"
    code, payload, err = _run(["dome", *SMALL, "--db", url, "--out", str(out)], capsys)
    assert code == 0, err
    assert payload["stored"] is True and payload["store_note"] is None
    assert payload["database"] == url and payload["sample"] is None
    (row,) = _designs(url)
    assert row.id == payload["design_id"]
    assert set(row.files) == {"png", "fold", "svg", "job", "report"}
    assert "stored design" in err


def test_the_embedded_default_database_counts_as_configured(
    isolated_station: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    settings = load_settings(None, {}).settings
    default = settings.database_url()
    assert main(["batches", "create", "PF-9"]) == 0  # creates the embedded SQLite file
    assert Path(str(default.database)).exists()
    capsys.readouterr()
    code, payload, err = _run(["dome", *SMALL, "--out", str(tmp_path / "d")], capsys)
    assert code == 0, err
    assert payload["stored"] is True and isinstance(payload["design_id"], int)


def test_no_store_skips_storing_and_contradicting_flags_are_bad_input(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d"
    code, payload, err = _run(
        ["dome", *SMALL, "--db", url, "--no-store", "--out", str(out)], capsys
    )
    assert code == 0, err
    assert payload["stored"] is False and payload["design_id"] is None
    assert payload["store_note"] == "--no-store"
    assert _designs(url) == []
    for flags in (["--store"], ["--sample", "PF-1-01"]):
        code, _, err = _run(["dome", *SMALL, "--db", url, "--no-store", *flags], capsys)
        assert code == 2 and "--no-store contradicts" in err


def test_store_creates_a_missing_database_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "new.sqlite"
    url = f"sqlite:///{path}"
    code, payload, err = _run(
        ["dome", *SMALL, "--db", url, "--store", "--out", str(tmp_path / "d")], capsys
    )
    assert code == 0, err
    assert path.exists() and payload["stored"] is True
    assert [r.id for r in _designs(url)] == [payload["design_id"]]


def test_a_failure_to_store_keeps_the_files_and_says_so(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from sqlalchemy.exc import OperationalError

    import pmt_lab.records

    def broken(*args: Any, **kwargs: Any) -> int:
        raise OperationalError("INSERT INTO design", {}, Exception("database is locked"))

    monkeypatch.setattr(pmt_lab.records, "store_design", broken)
    out = tmp_path / "d"
    code, _, err = _run(["dome", *SMALL, "--db", url, "--out", str(out)], capsys)
    assert code == 1
    assert f"written to {out}" in err and "database is locked" in err and "--no-store" in err
    for name in ("design.png", "design.fold", "design.svg", "design.json"):
        assert (out / name).is_file()
    assert _designs(url) == []


def test_impossible_calibration_is_refused_with_a_hint() -> None:
    s = Summary
    t2 = Table2(
        {"irr": s(1.7, 0.01, 5), "non": s(1.7, 0.01, 5)},
        {"irr": s(0.6, 0.01, 5), "non": s(0.9, 0.01, 5)},  # membrane shrinks less than rods
        s(-0.3, 0.01, 5),
    )
    with pytest.raises(Exception, match="not usable.*--ratios paper"):
        ratios_from_table2(t2, "sqlite:///lab.sqlite")
