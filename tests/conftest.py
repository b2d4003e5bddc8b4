"""Shared fixtures: every test runs with its own config and data folders.

A developer's own station config or database decides nothing here.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def isolated_station(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """Point the platform config/data folders at a temporary home and drop PMT_LAB_* vars."""
    home = tmp_path / "home"
    (home / "config").mkdir(parents=True)
    (home / "data").mkdir()
    for name in list(os.environ):
        if name.startswith("PMT_LAB_") or name in {"PGPASSWORD", "PGPASSFILE"}:
            monkeypatch.delenv(name)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(home / "config"))
    monkeypatch.setenv("XDG_DATA_HOME", str(home / "data"))
    monkeypatch.setenv("PMT_LAB_STATION__NAME", "test-station")
    monkeypatch.setenv("PMT_LAB_STATION__OPERATOR", "tester")
    yield home
