"""Measurement CSV import: every bad row reported by number, nothing imported on error;
on SQLite and PostgreSQL (lengths, types and constraints differ between them)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import func, select

from pmt_lab.cli import main
from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.csv_import import parse_measurements_csv
from pmt_lab.db.models import Measurement, Sample
from pmt_lab.errors import BadInputError

HEADER = "sample,step,region,quantity,value,unit"
GOOD = [f"{HEADER}", "S-01,1,irr,length,20.3,mm", "S-01,initial,non,length,19.8,mm"]


@pytest.fixture
def station(db_url: str) -> str:
    """Batch B1 with samples S-01, S-02, on each engine (conftest ``db_url``)."""
    url = db_url
    assert main(["batches", "create", "B1", "--db", url]) == 0
    assert main(["samples", "create", "--batch", "B1", "S-01", "S-02", "--db", url]) == 0
    return url


def _csv(tmp_path: Path, lines: list[str], name: str = "m.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _count(url: str) -> int:
    db = open_database(load_settings(overrides={"database.url": url}).settings)
    with db.read() as session:
        n = session.scalar(select(func.count()).select_from(Measurement))
    db.dispose()
    return int(n or 0)


@pytest.mark.parametrize(
    ("lines", "expected"),
    [
        (
            [HEADER.replace("region", "zone"), "S-01,1,irr,length,20,mm"],
            ["row 1 (header)", "unknown column(s) 'zone'", "missing column(s) region"],
        ),
        ([HEADER, "S-01,1,irr,length,20,kg"], ["row 2", "unit 'kg' is not a unit of length"]),
        ([HEADER, "S-01,1,both,length,20,mm"], ["row 2", "region 'both' must be 'irr' or 'non'"]),
        ([HEADER, "S-01,7,irr,length,20,mm"], ["row 2", "unknown step '7'"]),
        ([HEADER, "S-01,soaked,irr,length,20,mm"], ["row 2", "unknown step 'soaked'"]),
        ([HEADER, "S-01,1,irr,length,twenty,mm"], ["row 2", "value 'twenty' is not a number"]),
        ([HEADER, "S-01,1,irr,length,nan,mm"], ["row 2", "outside the plausible length range"]),
        ([HEADER, "S-01,1,irr,length,-2,mm"], ["row 2", "outside the plausible length range"]),
        ([HEADER, "S-01,1,irr,colour,2,mm"], ["row 2", "quantity 'colour'"]),
        (
            [HEADER, "S-01,1,irr,length,20,mm", "S-01,1,irr,length,20.1,mm"],
            ["row 3", "duplicate of row 2"],
        ),
        ([HEADER, "S-01,1,irr,length,20"], ["row 2", "has 5 fields, the header has 6"]),
        ([HEADER + ",time", "S-01,1,irr,length,20,mm,yesterday"], ["row 2", "not ISO 8601"]),
        ([HEADER], ["no measurement rows"]),
        ([""], ["the file is empty"]),
        (
            [HEADER, "S-01,1,irr,length,20,mm", "S-01,2,non,mass,x,g", "S-01,9,irr,length,1,mm"],
            ["2 bad row(s)", "row 3", "row 4"],
        ),
    ],
)
def test_bad_rows_are_listed_and_nothing_is_imported(
    tmp_path: Path,
    station: str,
    capsys: pytest.CaptureFixture[str],
    lines: list[str],
    expected: list[str],
) -> None:
    path = _csv(tmp_path, lines)
    assert main(["measurements", "import", str(path), "--db", station]) == 2
    err = capsys.readouterr().err
    for part in expected:
        assert part in err
    assert _count(station) == 0


def test_not_utf8_and_missing_file(tmp_path: Path, station: str, capsys) -> None:
    path = tmp_path / "latin1.csv"
    path.write_bytes(HEADER.encode() + b"\nS-\xe901,1,irr,length,20,mm\n")
    assert main(["measurements", "import", str(path), "--db", station]) == 2
    assert "not UTF-8" in capsys.readouterr().err
    assert main(["measurements", "import", str(tmp_path / "none.csv"), "--db", station]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_unknown_samples_are_refused_unless_created(tmp_path: Path, station: str, capsys) -> None:
    path = _csv(tmp_path, [HEADER, "S-01,1,irr,length,20,mm", "S-99,1,irr,length,20,mm"])
    assert main(["measurements", "import", str(path), "--db", station]) == 2
    assert "row 3: unknown sample 'S-99'" in capsys.readouterr().err
    assert _count(station) == 0
    assert (
        main(["measurements", "import", str(path), "--db", station, "--create-in", "B1", "--json"])
        == 0
    )
    assert json.loads(capsys.readouterr().out) == {
        "rows": 2,
        "samples": 2,
        "created_samples": 1,
        "file_sha256": json.loads(
            json.dumps(__import__("hashlib").sha256(path.read_bytes()).hexdigest())
        ),
    }


def test_import_converts_units_records_who_and_refuses_reimport(
    tmp_path: Path, station: str, capsys
) -> None:
    lines = [
        HEADER + ",operator,time,instrument",
        "S-01,1,irr,length,2.03,cm,grace,2026-03-01T10:00:00Z,caliper-7",
        "S-01,2,non,mass,512,mg,,,",
        "S-02,swollen,irr,thickness,560,µm,,2026-03-02T10:00:00+01:00,",
    ]
    path = _csv(tmp_path, lines)
    assert main(["measurements", "import", str(path), "--db", station, "--operator", "ada"]) == 0
    assert "imported 3 measurement(s) for 2 sample(s)" in capsys.readouterr().out
    db = open_database(load_settings(overrides={"database.url": station}).settings)
    with db.read() as session:
        rows = session.execute(select(Sample.label, Measurement).join(Sample)).all()
        by = {(label, m.quantity): m for label, m in rows}
    db.dispose()
    length = by[("S-01", "length")]
    assert length.value == pytest.approx(20.3)
    assert (length.unit, length.operator, length.instrument) == ("mm", "grace", "caliper-7")
    assert length.station == "test-station"
    mass = by[("S-01", "mass")]
    assert mass.value == pytest.approx(0.512) and mass.operator == "ada"
    thickness = by[("S-02", "thickness")]
    assert thickness.value == pytest.approx(0.56) and thickness.time.hour == 9
    assert main(["measurements", "import", str(path), "--db", station]) == 2
    assert "already in the database" in capsys.readouterr().err
    assert _count(station) == 3


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_any_bytes_give_rows_or_a_bad_input_error(data: bytes) -> None:
    try:
        rows = parse_measurements_csv(HEADER.encode() + b"\n" + data)
    except BadInputError:
        return
    assert rows and all(r.quantity in ("length", "mass", "thickness") for r in rows)


@given(st.lists(st.text(max_size=12), min_size=6, max_size=6))
def test_any_text_row_gives_rows_or_a_bad_input_error(fields: list[str]) -> None:
    import csv
    import io

    buffer = io.StringIO()
    csv.writer(buffer).writerows([HEADER.split(","), fields])
    try:
        parse_measurements_csv(buffer.getvalue().encode())
    except BadInputError:
        pass


@pytest.mark.parametrize("step", ["²", "٣x", "1²", "⑥"])
def test_digit_like_characters_are_not_step_numbers(step: str) -> None:
    """Found by the text-row property: ``'²'.isdigit()`` is true but ``int('²')`` fails."""
    from pmt_lab.steps import parse_step

    with pytest.raises(BadInputError, match="unknown step"):
        parse_step(step)


@pytest.mark.parametrize(
    ("sample", "expected"),
    [
        ("S-" + "x" * 998, "must be 1–64 characters"),
        ('"S-01\nS-02"', "must be 1–64 characters"),
    ],
)
def test_created_samples_obey_the_label_rules(
    tmp_path: Path, station: str, capsys: pytest.CaptureFixture[str], sample: str, expected: str
) -> None:
    """``--create-in`` created any label, 1 000 characters or with newlines, that
    ``samples create`` refuses (and PostgreSQL's VARCHAR(64) then refused with a
    traceback)."""
    path = _csv(tmp_path, [HEADER, f"{sample},1,irr,length,20,mm"])
    assert main(["measurements", "import", str(path), "--db", station, "--create-in", "B1"]) == 2
    err = capsys.readouterr().err
    assert "row 2" in err and expected in err and "Traceback" not in err
    assert _count(station) == 0


def test_a_time_that_leaves_the_calendar_is_a_bad_row(
    tmp_path: Path, station: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """0001-01-01 at +01:00 is before year 1 in UTC: an OverflowError traceback before."""
    path = _csv(tmp_path, [HEADER + ",time", "S-01,1,irr,length,20,mm,0001-01-01T00:00:00+01:00"])
    assert main(["measurements", "import", str(path), "--db", station]) == 2
    err = capsys.readouterr().err
    assert "row 2: time" in err and "1–9999" in err
    assert _count(station) == 0


def test_a_file_over_several_chunks_is_imported_whole_or_not_at_all(
    tmp_path: Path,
    station: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Staged in chunks, moved in one transaction: a bad last row leaves nothing (no
    measurement, no staged row), a good file arrives whole, with the source that did
    not fit PostgreSQL's VARCHAR(32)."""
    from pmt_lab.db import csv_import
    from pmt_lab.db.models import ImportRow

    monkeypatch.setattr(csv_import, "CHUNK_ROWS", 7)
    lines = [HEADER + ",time"] + [
        f"S-{k % 3:02d},1,irr,length,{20 + k * 1e-3:.3f},mm,2026-03-01T10:00:{k:02d}Z"
        for k in range(50)
    ]
    bad = _csv(tmp_path, [*lines, "S-01,9,irr,length,1,mm,"], "bad.csv")
    assert main(["measurements", "import", str(bad), "--db", station, "--create-in", "B1"]) == 2
    assert "row 52: unknown step '9'" in capsys.readouterr().err
    dup = _csv(tmp_path, [*lines, lines[5]], "dup.csv")
    assert main(["measurements", "import", str(dup), "--db", station, "--create-in", "B1"]) == 2
    assert "row 52: duplicate of row 6" in capsys.readouterr().err
    good = _csv(tmp_path, lines, "good.csv")
    assert main(["measurements", "import", str(good), "--db", station, "--create-in", "B1"]) == 0
    assert "imported 50 measurement(s) for 3 sample(s)" in capsys.readouterr().out
    db = open_database(load_settings(overrides={"database.url": station}).settings)
    with db.read() as session:
        assert session.scalar(select(func.count()).select_from(ImportRow)) == 0
        sources = set(session.scalars(select(Measurement.source)))
        assert sources == {"csv:" + __import__("hashlib").sha256(good.read_bytes()).hexdigest()}
    db.dispose()
    assert _count(station) == 50
    # the same file again: every row is already there
    assert main(["measurements", "import", str(good), "--db", station]) == 2
    assert "50 bad row(s)" in capsys.readouterr().err
