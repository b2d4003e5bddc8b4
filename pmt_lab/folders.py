"""Station data folders created with one explicit mode, whatever the process umask.

``Path.mkdir`` applies the umask: under ``umask 000`` the data folder, the file store and the
scan folders would come out ``0777`` (anyone on the machine may replace a stored bitmap or
scan). :func:`make_dirs` creates the missing folders of a path with :data:`DATA_DIR_MODE`
and leaves folders that already exist as they are (an operator's own choice stands).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

logger = logging.getLogger(__name__)

DATA_DIR_MODE = 0o750
"""Mode of every folder the station creates: owner full access, group (the lab's other
accounts) read and enter, nobody else. docs/station.md ("Data folders")."""


def make_dirs(path: Path, mode: int = DATA_DIR_MODE) -> Path:
    """Create ``path`` and its missing parents with ``mode`` exactly; return ``path``.

    Parameters
    ----------
    path
        Folder to create (existing components are not touched).
    mode
        Permission bits of the newly created folders (default :data:`DATA_DIR_MODE`).

    Returns
    -------
    path
        The same path, now an existing folder.
    """
    path = Path(path)
    missing: list[Path] = []
    here = path
    while not here.exists() and here != here.parent:
        missing.append(here)
        here = here.parent
    path.mkdir(parents=True, exist_ok=True)
    for folder in reversed(missing):
        try:
            os.chmod(folder, mode)  # mkdir's mode is masked by the umask; chmod is not
        except FileNotFoundError:  # removed by someone else in between: nothing to fix
            logger.debug("folder %s vanished before its mode was set", folder)
    return path


def database_key(url: str) -> str:
    """A short stable key of a database URL (12 hex digits of its sha256).

    Folders that hold one database's runs (dry-run scans…) are named with it, so that run 1
    of one database never shares a folder with run 1 of another. Pass the URL with the
    password hidden (:attr:`pmt_lab.db.database.Database.url`): the key must not depend on
    a secret, and a changed password is still the same database.
    """
    return hashlib.sha256(url.encode()).hexdigest()[:12]


def run_scan_folder(data_dir: Path, url: str, run_id: int) -> Path:
    """Where a dry run's simulated scans of run ``run_id`` of the database at ``url`` go:
    ``<data_dir>/dry-run/db-<key>/run-<id>`` (see :func:`database_key`)."""
    return Path(data_dir) / "dry-run" / f"db-{database_key(url)}" / f"run-{run_id}"
