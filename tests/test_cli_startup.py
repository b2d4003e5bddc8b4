"""The CLI imports only the module of the command it runs, and its command list is right."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from pmt_lab.cli import COMMANDS, _command_named, build_parser

#: What the quick commands must not load: each costs 0.1-1 s of start-up.
HEAVY = ("numpy", "sqlalchemy", "textual", "scipy", "trimesh", "numba", "PIL")


def _subcommands(
    parser: argparse.ArgumentParser,
) -> argparse._SubParsersAction[argparse.ArgumentParser]:
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(actions) == 1
    return actions[0]


def test_the_command_list_is_what_the_modules_register() -> None:
    subparsers = _subcommands(build_parser())
    registered = {action.dest: action.help for action in subparsers._choices_actions}
    assert registered == {name: help_text for name, (_module, help_text) in COMMANDS.items()}
    assert list(subparsers.choices) == list(COMMANDS)


def test_a_lazy_parser_builds_only_its_command() -> None:
    subparsers = _subcommands(build_parser("status", every=False))
    assert subparsers.choices["status"].get_default("handler") is not None
    assert subparsers.choices["design"].get_default("handler") is None
    assert list(subparsers.choices) == list(COMMANDS)


@pytest.mark.parametrize(
    ("arguments", "command"),
    [
        ([], None),
        (["--version"], None),
        (["-vv", "design", "dome"], "design"),
        (["--config", "status", "design"], "design"),
        (["--conf", "x.toml", "status"], "status"),
        (["--config=x.toml", "status", "--json"], "status"),
        (["--", "status"], "status"),
        (["nonsense"], "nonsense"),
    ],
)
def test_the_command_is_found_past_the_top_level_options(
    arguments: list[str], command: str | None
) -> None:
    assert _command_named(arguments) == command


def _run_and_list_modules(tmp_path: Path, *arguments: str) -> tuple[str, list[str]]:
    """Run ``main(arguments)`` in a fresh interpreter; return its stdout and heavy imports."""
    config = tmp_path / "station.toml"
    config.write_text(f'[station]\nname = "t"\n[database]\ndata_dir = "{tmp_path}"\n')
    script = (
        "import contextlib, io, json, sys\n"
        "from pmt_lab.cli import main\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):\n"
        f"    main({list(arguments)!r})\n"
        f"heavy = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "print(json.dumps([out.getvalue(), heavy]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        check=True,
        env={"PMT_LAB_CONFIG": str(config), "PATH": "/usr/bin:/bin"},
        timeout=60,
    )
    stdout, heavy = json.loads(done.stdout)
    return stdout, heavy


@pytest.mark.parametrize("arguments", [["--version"], ["--help"], ["status", "--json"], []])
def test_quick_commands_import_nothing_heavy(tmp_path: Path, arguments: list[str]) -> None:
    stdout, heavy = _run_and_list_modules(tmp_path, *arguments)
    assert heavy == []
    if arguments == ["--help"]:
        assert all(name in stdout for name in COMMANDS)
    if arguments[:1] == ["status"]:
        status = json.loads(stdout)
        assert status["station"] == "t"
        assert status["database"] == f"sqlite:///{tmp_path / 'pmt-lab.sqlite'}"
    if not arguments:  # piped: the station's status
        assert stdout.startswith("station   t")


def test_the_shown_database_is_sqlalchemys_rendering(tmp_path: Path) -> None:
    from pmt_lab.config import load_settings

    for url in (None, "postgresql+psycopg://pmt:secret@db.lab/pmt"):
        settings = load_settings(overrides={"database.url": url}).settings
        assert settings.database_shown() == settings.database_url().render_as_string(
            hide_password=True
        )
