"""Station config: sources, provenance, validation messages and password handling."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from pmt_lab.cli import main
from pmt_lab.config import default_config_path, default_config_text, load_settings
from pmt_lab.errors import BadInputError


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_defaults_apply_without_a_file() -> None:
    loaded = load_settings()
    assert not loaded.file_exists
    assert loaded.file == default_config_path()
    assert loaded.settings.database_url().drivername == "sqlite"
    assert loaded.settings.lamp.irradiance == 20.0


def test_priority_is_default_file_env_cli(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = _write(
        tmp_path / "s.toml",
        '[lamp]\nirradiance = 18.5\ntimeout = 3\n[balance]\nurl = "/dev/ttyUSB0"\n',
    )
    monkeypatch.setenv("PMT_LAB_LAMP__TIMEOUT", "4.5")
    loaded = load_settings(cfg, {"database.url": "sqlite:///x.db"})
    s = loaded.settings
    assert (s.lamp.irradiance, s.lamp.timeout, s.balance.url) == (18.5, 4.5, "/dev/ttyUSB0")
    assert loaded.origins["lamp.irradiance"] == f"file {cfg}"
    assert loaded.origins["lamp.timeout"] == "env PMT_LAB_LAMP__TIMEOUT"
    assert loaded.origins["database.url"] == "cli database.url"
    assert "balance.timeout" not in loaded.origins  # default


def test_env_var_names_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = _write(tmp_path / "env.toml", '[station]\nname = "bench-3"\n')
    monkeypatch.setenv("PMT_LAB_CONFIG", str(cfg))
    monkeypatch.delenv("PMT_LAB_STATION__NAME")
    assert load_settings().settings.station.name == "bench-3"


def test_missing_explicit_file_is_bad_input(tmp_path: Path) -> None:
    with pytest.raises(BadInputError, match="does not exist"):
        load_settings(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[lamp]\nirradiance = 500\n", ["lamp.irradiance", "500", "<= 200"]),
        ("[lamp]\ntimeout = -1\n", ["lamp.timeout", "-1", "> 0"]),
        ('[database]\nbackup_keep = "many"\n', ["database.backup_keep", "'many'", ">= 1"]),
        ("[lamp]\ncolour = 'blue'\n", ["unknown field", "lamp.colour"]),
        ("[nonsense]\nx = 1\n", ["unknown field", "nonsense"]),
        ("[lamp\n", ["not valid TOML"]),
        ('[database]\nurl = "::not a url::"\n', ["database.url", "not an SQLAlchemy URL"]),
    ],
)
def test_invalid_config_names_file_field_value_range(
    tmp_path: Path, text: str, expected: list[str]
) -> None:
    cfg = _write(tmp_path / "bad.toml", text)
    with pytest.raises(BadInputError) as info:
        load_settings(cfg)
    message = str(info.value)
    assert str(cfg) in message
    for part in expected:
        assert part in message


def test_invalid_config_exits_2_through_the_cli(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _write(tmp_path / "bad.toml", "[lamp]\nirradiance = 0\n")
    assert main(["--config", str(cfg), "config", "show"]) == 2
    err = capsys.readouterr().err
    assert "lamp.irradiance" in err and "0" in err and "> 0" in err and str(cfg) in err


def test_env_value_error_names_the_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PMT_LAB_LAMP__IRRADIANCE", "-3")
    with pytest.raises(
        BadInputError, match="env PMT_LAB_LAMP__IRRADIANCE: field lamp.irradiance = '?-3"
    ):
        load_settings()


@pytest.mark.parametrize(
    "text",
    ['[database]\npassword = "hunter2"\n', '[database]\nurl = "postgresql://pmt:hunter2@db/pmt"\n'],
)
def test_passwords_are_refused_in_the_file(tmp_path: Path, text: str) -> None:
    cfg = _write(tmp_path / "pw.toml", text)
    with pytest.raises(BadInputError, match="passwords must not be stored") as info:
        load_settings(cfg)
    assert "hunter2" not in str(info.value)


def test_password_from_env_is_used_but_never_shown(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    cfg = _write(
        tmp_path / "pg.toml", '[database]\nurl = "postgresql+psycopg://pmt@127.0.0.1:5433/pmt"\n'
    )
    monkeypatch.setenv("PMT_LAB_DATABASE__PASSWORD", "s3cr3t-pw")
    loaded = load_settings(cfg)
    assert loaded.settings.database_url().password == "s3cr3t-pw"
    with caplog.at_level(logging.DEBUG):
        assert main(["-vv", "--config", str(cfg), "config", "show"]) == 0
        assert main(["-vv", "--config", str(cfg), "config", "show", "--json"]) == 0
        assert main(["-vv", "--config", str(cfg), "status"]) == 0
    out = capsys.readouterr()
    assert "s3cr3t-pw" not in out.out + out.err + caplog.text
    assert "***" in out.out


def test_config_show_lists_every_field_with_its_origin(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _write(tmp_path / "c.toml", '[printer]\nprofile = "photon-mono"\n')
    assert main(["--config", str(cfg), "config", "show", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    values = payload["values"]
    assert values["printer.profile"] == {"value": "photon-mono", "source": f"file {cfg}"}
    assert values["station.name"]["source"] == "env PMT_LAB_STATION__NAME"
    assert values["lamp.irradiance"]["source"] == "default"
    assert main(["--config", str(cfg), "config", "show"]) == 0
    text = capsys.readouterr().out
    assert "printer.profile" in text and f"[file {cfg}]" in text


def test_config_init_writes_a_file_that_loads_to_the_defaults(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "new" / "config.toml"
    assert main(["config", "init", str(target)]) == 0
    text = target.read_text()
    assert "# irradiance = 20.0" in text and "mW/cm²" in text
    assert load_settings(target).settings.model_dump() == load_settings().settings.model_dump()
    assert main(["config", "init", str(target)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["config", "init", str(target), "--force"]) == 0


def test_uncommented_default_file_is_valid(tmp_path: Path) -> None:
    lines = [
        line[2:] if line.startswith("# ") and " = " in line else line
        for line in default_config_text().splitlines()
    ]
    cfg = _write(tmp_path / "full.toml", "\n".join(lines))
    settings = load_settings(cfg).settings
    assert settings.lamp.irradiance == 20.0


def test_a_lamp_current_above_its_limit_is_refused_at_start(tmp_path: Path) -> None:
    """lamp.current 5 A over max_current 1 A was accepted and failed 36 protocol-hours
    into a run, at the post-cure."""
    path = _write(tmp_path / "c.toml", "[lamp]\ncurrent = 5.0\nmax_current = 1.0\n")
    with pytest.raises(BadInputError, match=r"lamp.current 5 A is above lamp.max_current 1 A"):
        load_settings(path)
    assert load_settings(path, {"lamp.max_current": "6"}).settings.lamp.current == 5.0


def test_consecutive_fault_limit_is_a_bounded_setting(tmp_path: Path) -> None:
    assert load_settings().settings.station.max_consecutive_faults == 3
    path = _write(tmp_path / "c.toml", "[station]\nmax_consecutive_faults = 0\n")
    with pytest.raises(BadInputError, match="max_consecutive_faults"):
        load_settings(path)


def test_a_password_in_a_bad_url_is_never_printed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A URL with a password and a port that is not a number: config show printed
    ``field database.url = 'postgresql+psycopg://pmt:hunter2@…'``."""
    url = "postgresql+psycopg://pmt:hunter2@db.example:54x2/pmt"
    monkeypatch.setenv("PMT_LAB_DATABASE__URL", url)
    assert main(["config", "show"]) == 2
    err = capsys.readouterr().err
    assert "hunter2" not in err
    assert "pmt:***@db.example:54x2" in err
