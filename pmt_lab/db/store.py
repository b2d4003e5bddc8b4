"""Content-addressed file store for bitmaps, printer jobs, FOLD files, scans and maps.

A file is kept once, under its sha256: ``<root>/ab/abcdef…`` plus the original suffix is
*not* part of the name (the database row keeps name and kind). Writes are atomic (temp
file, fsync, rename, fsync of the folder), so a crash leaves either the whole file or
nothing under its final name. Writing the same content twice is a no-op. The store never
deletes; a file whose database transaction rolled back is merely unreferenced.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from pmt_lab.errors import WorkFailedError
from pmt_lab.folders import make_dirs

_CHUNK = 1 << 20


def sha256_bytes(data: bytes) -> str:
    """Return the hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    """Return the hex sha256 of the file at ``path``, read in chunks."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        while chunk := handle.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class FileStore:
    """Files addressed by the sha256 of their content.

    Parameters
    ----------
    root
        Folder of the store; created on first write.
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def path(self, sha256: str) -> Path:
        """Return where the file with this hash lives (it may not exist)."""
        if len(sha256) != 64 or any(c not in "0123456789abcdef" for c in sha256):
            raise ValueError(f"not a sha256 hex digest: {sha256!r}")
        return self.root / sha256[:2] / sha256

    def __contains__(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def put_bytes(self, data: bytes) -> str:
        """Store ``data`` and return its sha256."""
        digest = sha256_bytes(data)
        target = self.path(digest)
        if target.is_file():
            return digest
        make_dirs(target.parent)
        fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=".incoming-")
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp_name, target)
        except BaseException:
            Path(tmp_name).unlink(missing_ok=True)
            raise
        _fsync_dir(target.parent)
        return digest

    def put_file(self, source: Path) -> str:
        """Store a copy of the file at ``source`` and return its sha256.

        Streamed (hashed, then copied in blocks): a large file is never in memory whole.
        """
        digest = sha256_file(source)
        target = self.path(digest)
        if target.is_file():
            return digest
        make_dirs(target.parent)
        fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=".incoming-")
        try:
            with os.fdopen(fd, "wb") as handle, Path(source).open("rb") as src:
                shutil.copyfileobj(src, handle, 1 << 20)
                handle.flush()
                os.fsync(handle.fileno())
            if sha256_file(Path(tmp_name)) != digest:
                raise WorkFailedError(f"{source} changed while it was being stored")
            os.replace(tmp_name, target)
        except BaseException:
            Path(tmp_name).unlink(missing_ok=True)
            raise
        _fsync_dir(target.parent)
        return digest

    def read_bytes(self, sha256: str) -> bytes:
        """Return the content of a stored file, checking it still matches its hash.

        Raises
        ------
        WorkFailedError
            The file is missing or its content no longer matches its name.
        """
        path = self.path(sha256)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise WorkFailedError(f"file {sha256} is missing from the store {self.root}") from None
        if sha256_bytes(data) != sha256:
            raise WorkFailedError(f"stored file {path} is corrupt: its content changed")
        return data
