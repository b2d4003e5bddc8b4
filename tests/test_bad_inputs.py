"""Every bad input an outside audit found: exit 2 (1 for an unreachable server) with a
message on stderr, never a traceback, and no secret in it.

Each row once ended in a traceback (exit 1), ran for minutes or filled the memory, or was
accepted; the comment on each says which.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pmt_lab.cli import main

PLY_BAD_FACE = (
    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    "0 0 0\n10 0 0\n0 10 0\n3 0 1 7\n"
)


def _files(tmp: Path) -> dict[str, str]:
    (tmp / "rand.sqlite").write_bytes(bytes(range(256)) * 16)
    (tmp / "latin1.toml").write_bytes(b"[station]\nname = 'caf\xe9'\n")
    (tmp / "port.toml").write_text('[database]\nurl = "postgresql+psycopg://pmt@db:54x2/pmt"\n')
    (tmp / "lamp.toml").write_text("[lamp]\ncurrent = 5.0\nmax_current = 1.0\n")
    (tmp / "bad.ply").write_text(PLY_BAD_FACE)
    (tmp / "afile").write_text("")
    (tmp / "times.csv").write_text(
        "sample,step,region,quantity,value,unit,time\nS,1,irr,length,20,mm,0001-01-01T00:00+01:00\n"
    )
    return {"tmp": str(tmp)}


#: designs that are wrongly accepted write here, never into the working folder
DESIGN_OUT = ["--out", "{tmp}/design", "--no-store"]

CASES = [
    # (id, argv, config file or None, code, expected part of the message)
    (
        "remesh-0.001",
        ["design", "dome", "--remesh", "0.001", *DESIGN_OUT],
        None,
        2,
        "target triangles",
    ),
    ("rings-100000", ["design", "dome", "--rings", "100000", *DESIGN_OUT], None, 2, "--rings"),
    ("rings-over-work", ["design", "dome", "--rings", "40", *DESIGN_OUT], None, 2, "at most 6000"),
    (
        "diagonal-negative",
        ["design", "dome", "--diagonal", "-60", *DESIGN_OUT],
        None,
        2,
        "--diagonal",
    ),
    ("remesh-nan", ["design", "dome", "--remesh", "nan", *DESIGN_OUT], None, 2, "--remesh: nan"),
    ("sim-load-nan", ["sim", "balance", "--load", "nan"], None, 2, "--load: nan"),
    ("sim-duration-negative", ["sim", "balance", "--duration", "-1"], None, 2, "--duration"),
    ("config-not-utf8", ["config", "show"], "latin1.toml", 2, "not UTF-8"),
    ("config-bad-port", ["config", "show"], "port.toml", 2, "database.url"),
    ("lamp-over-limit", ["config", "show"], "lamp.toml", 2, "above lamp.max_current"),
    (
        "csv-time-overflow",
        ["measurements", "import", "{tmp}/times.csv", "--db", "sqlite:///{tmp}/m.sqlite"],
        None,
        2,
        "1–9999",
    ),
    ("ply-face-index", ["evaluate", "{tmp}/bad.ply", "dome"], None, 2, "out of range"),
    (
        "sqlite-random-bytes",
        ["db", "status", "--db", "sqlite:///{tmp}/rand.sqlite"],
        None,
        2,
        "not an SQLite",
    ),
    ("unknown-dialect", ["db", "status", "--db", "foo://x/y"], None, 2, "database URL"),
    (
        "bad-revision",
        ["db", "upgrade", "zzz", "--db", "sqlite:///{tmp}/ok.sqlite"],
        None,
        2,
        "revision",
    ),
    (
        "output-under-a-file",
        ["design", "dome", "--rings", "1", "--out", "{tmp}/afile/sub", "--no-store"],
        None,
        2,
        "a file is in the way",
    ),
    (
        "unreachable-postgresql",
        ["db", "status", "--db", "postgresql+psycopg://pmt:hunter2@127.0.0.1:1/x"],
        None,
        1,
        "cannot",
    ),
]


@pytest.mark.parametrize(
    ("argv", "config", "code", "expected"),
    [pytest.param(*case[1:], id=case[0]) for case in CASES],
)
def test_bad_input_is_a_message_with_its_exit_code(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    config: str | None,
    code: int,
    expected: str,
) -> None:
    names = _files(tmp_path)
    if config is not None:
        monkeypatch.setenv("PMT_LAB_CONFIG", str(tmp_path / config))
    try:
        result = main([part.format(**names) for part in argv])
    except SystemExit as exc:  # argparse refuses the option's value
        result = int(exc.code or 0)
    err = capsys.readouterr().err
    assert result == code, err
    assert expected in err
    assert "Traceback" not in err and "hunter2" not in err


def test_a_bad_dry_run_target_leaves_no_records(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It left a batch, a sample and events behind before the target was read."""
    from sqlalchemy import create_engine, inspect, text

    url = f"sqlite:///{tmp_path / 'dry.sqlite'}"
    assert main(["dry-run", "--target", str(tmp_path / "nosuch.stl"), "--db", url]) == 2
    assert "nosuch.stl" in capsys.readouterr().err
    engine = create_engine(url)
    with engine.connect() as conn:
        tables = set(inspect(conn).get_table_names())
        for table in {"batch", "sample", "event"} & tables:
            assert conn.execute(text(f"SELECT count(*) FROM {table}")).scalar_one() == 0
    engine.dispose()
