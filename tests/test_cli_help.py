"""Every ``--help`` of every command and sub-command exits 0 and prints its usage.

argparse formats help strings with ``%``: a bare ``%`` in a help text ("% of diagonal")
only fails when that page is printed, so the test walks the whole parser tree rather than
a list of commands that would go stale.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator

import pytest

from pmt_lab.cli import build_parser, main


def _walk(parser: argparse.ArgumentParser, path: tuple[str, ...]) -> Iterator[tuple[str, ...]]:
    yield path
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            seen: set[int] = set()
            for name, sub in action.choices.items():
                if id(sub) in seen:  # an alias of a command already walked
                    continue
                seen.add(id(sub))
                yield from _walk(sub, (*path, name))


PATHS = list(_walk(build_parser(), ()))


def test_the_walk_finds_the_nested_commands() -> None:
    assert ("report", "deviations") in PATHS
    assert ("printer", "calibration-pattern") in PATHS
    assert len(PATHS) > 20


@pytest.mark.parametrize("path", PATHS, ids=lambda p: " ".join(p) or "pmt-lab")
def test_help_exits_0(path: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([*path, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: pmt-lab")
    assert "Traceback" not in out
