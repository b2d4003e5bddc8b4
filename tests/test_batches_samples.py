"""Registering batches and samples from the command line, and reading them back."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pmt_lab.cli import main
from pmt_lab.db.migrate import head_revision


@pytest.fixture
def url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'st.sqlite'}"


def test_register_list_and_show(url: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["batches", "create", "PF-2026-03", "--db", url, "--operator", "ada"]) == 0
    assert main(["samples", "create", "--batch", "PF-2026-03", "--count", "3", "--db", url]) == 0
    assert main(["samples", "create", "--batch", "PF-2026-03", "dome-A", "--db", url]) == 0
    capsys.readouterr()
    assert main(["batches", "list", "--db", url, "--json"]) == 0
    (batch,) = json.loads(capsys.readouterr().out)["batches"]
    assert (batch["label"], batch["samples"], batch["operator"]) == ("PF-2026-03", 4, "ada")
    assert main(["samples", "list", "--db", url, "--batch", "PF-2026-03", "--json"]) == 0
    labels = [s["label"] for s in json.loads(capsys.readouterr().out)["samples"]]
    assert labels == ["PF-2026-03-01", "PF-2026-03-02", "PF-2026-03-03", "dome-A"]
    assert main(["samples", "show", "dome-A", "--db", url, "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["batch"] == "PF-2026-03" and shown["status"] == "registered"
    assert [e["kind"] for e in shown["events"]] == ["sample.created"]
    assert shown["events"][0]["station"] == "test-station"
    assert main(["batches", "show", "PF-2026-03", "--db", url]) == 0
    text = capsys.readouterr().out
    assert "samples      4" in text and "dome-A" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["batches", "show", "nope"], "no batch 'nope'"),
        (["samples", "show", "nope"], "no sample 'nope'"),
        (["samples", "create", "--batch", "nope", "X"], "no batch 'nope'"),
        (["samples", "create", "--batch", "B", "a,b"], "without commas"),
        (["samples", "create", "--batch", "B", "X", "X"], "given twice: X"),
        (["samples", "create", "--batch", "B", "--count", "0"], "--count: 0 is outside [1, 500]"),
        (["samples", "create", "--batch", "B"], "no sample labels"),
        (["batches", "create", "B"], "batch 'B' already exists"),
    ],
)
def test_bad_requests_exit_2_and_say_why(url: str, capsys, argv: list[str], message: str) -> None:
    assert main(["batches", "create", "B", "--db", url]) == 0
    capsys.readouterr()
    try:
        code = main([*argv, "--db", url])
    except SystemExit as exc:  # argparse refuses an option's value before any handler runs
        code = int(exc.code or 0)
    assert code == 2
    assert message in capsys.readouterr().err


def test_existing_sample_label_is_refused_whole(url: str, capsys) -> None:
    assert main(["batches", "create", "B", "--db", url]) == 0
    assert main(["samples", "create", "--batch", "B", "S1", "--db", url]) == 0
    assert main(["samples", "create", "--batch", "B", "S2", "S1", "--db", url]) == 2
    assert "already exist: S1" in capsys.readouterr().err
    assert main(["samples", "list", "--db", url, "--json"]) == 0
    assert [s["label"] for s in json.loads(capsys.readouterr().out)["samples"]] == ["S1"]


def test_status_and_db_commands(url: str, capsys) -> None:
    assert main(["status", "--db", url, "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["station"] == "test-station" and status["devices"]["balance"] == "sim"
    assert main(["db", "status", "--db", url, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["revision"] is None
    assert main(["db", "upgrade", "--db", url]) == 0
    assert f"(empty) -> {head_revision()}" in capsys.readouterr().out
    assert main(["db", "status", "--db", url, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["up_to_date"] is True


def test_no_arguments_shows_the_station(capsys) -> None:
    assert main([]) == 0
    assert "station   test-station" in capsys.readouterr().out
