"""Data folders get one explicit mode whatever the umask (issue #23: under umask 000 the data
folder, the file store and the scan folders came out 0777)."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest

from pmt_lab.db.database import create_db_engine
from pmt_lab.db.store import FileStore
from pmt_lab.folders import DATA_DIR_MODE, make_dirs, run_scan_folder


@pytest.fixture
def open_umask() -> Iterator[None]:
    old = os.umask(0)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_mode_is_documented_and_private() -> None:
    assert DATA_DIR_MODE == 0o750
    assert "0o750" in (Path(__file__).parents[2] / "docs" / "station.md").read_text()


def test_make_dirs_ignores_the_umask_and_leaves_existing_folders(
    tmp_path: Path, open_umask: None
) -> None:
    tmp_path.chmod(0o755)
    made = make_dirs(tmp_path / "a" / "b" / "c")
    for folder in (tmp_path / "a", tmp_path / "a" / "b", made):
        assert _mode(folder) == 0o750, folder
    assert _mode(tmp_path) == 0o755  # not created here: not touched


def test_sqlite_data_folder_and_file_store_under_umask_000(
    tmp_path: Path, open_umask: None
) -> None:
    data = tmp_path / "data"
    create_db_engine(f"sqlite:///{data / 'pmt-lab.sqlite'}").dispose()
    assert _mode(data) == 0o750
    store = FileStore(data / "files")
    digest = store.put_bytes(b"bitmap bytes")
    assert _mode(data / "files") == 0o750
    assert _mode(store.path(digest).parent) == 0o750
    assert _mode(store.path(digest)) & 0o077 == 0  # mkstemp: the owner's only


def test_simulated_scan_folder_under_umask_000(tmp_path: Path, open_umask: None) -> None:
    from pmt_lab.evaluation.synthetic import spherical_cap
    from pmt_lab.simulators.film import scan_film

    cap = spherical_cap(spacing=4.0)
    folder = run_scan_folder(tmp_path / "data", "sqlite:///x.sqlite", 1)
    written, _ = scan_film(cap.vertices, cap.faces, folder / "scan.stl", seed=1)
    assert written.is_file()
    for path in (tmp_path / "data", tmp_path / "data" / "dry-run", folder.parent, folder):
        assert _mode(path) == 0o750, path


def test_scan_folders_of_two_databases_differ(tmp_path: Path) -> None:
    a = run_scan_folder(tmp_path, "sqlite:////lab/a.sqlite", 1)
    b = run_scan_folder(tmp_path, "postgresql://lab:***@host/pmt", 1)
    assert a != b and a.name == b.name == "run-1"
    assert a == run_scan_folder(tmp_path, "sqlite:////lab/a.sqlite", 1)  # stable
