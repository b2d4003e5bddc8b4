"""
store.py
--------

Where finished sweep points live: one small Parquet file per point under its content key
(``<cache>/<key[:2]>/<key>.parquet``), written atomically (temp file, fsync, rename) the
moment the point finishes, and the point's files in the content-addressed
:class:`~pmt_lab.db.store.FileStore`. A cache folder shared by two sweeps (the default:
the station's data folder) lets the second take the first's finished points.

Imports pandas and pyarrow (the ``sweep`` extra): only the sweep command loads it.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from pmt_lab.db.store import FileStore
from pmt_lab.errors import WorkFailedError
from pmt_lab.sweeps.point import RESULT_FIELDS
from pmt_lab.sweeps.spec import Point

logger = logging.getLogger(__name__)


class PointCache:
    """Finished points by content key, and their files.

    Parameters
    ----------
    root
        Folder of the per-point Parquet files.
    files
        The file store that keeps the points' design files.
    """

    def __init__(self, root: Path, files: FileStore) -> None:
        self.root = Path(root)
        self.files = files

    def path(self, key: str) -> Path:
        """Where the point with this key is kept."""
        return self.root / key[:2] / f"{key}.parquet"

    def has(self, key: str) -> bool:
        """A finished record for this key exists."""
        return self.path(key).is_file()

    def read(self, key: str) -> dict[str, Any]:
        """The stored record of one point (one row as a dict)."""
        path = self.path(key)
        try:
            frame = pd.read_parquet(path)
        except Exception as exc:  # pyarrow raises several kinds for a damaged file
            raise WorkFailedError(f"sweep point cache {path} is unreadable ({exc})") from exc
        row: dict[str, Any] = frame.iloc[0].to_dict()
        return row

    def put(self, point: Point, record: dict[str, Any]) -> dict[str, Any]:
        """Keep a finished point: its files into the file store, its row atomically.

        Returns
        -------
        row
            What was written: the point's identity, swept values, numbers, error, the
            sha256 of each file (``files`` as JSON: name -> sha256) and when.
        """
        hashes = {name: self.files.put_bytes(data) for name, data in record["files"].items()}
        row = make_row(point, record, hashes)
        path = self.path(point.key)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".incoming-", suffix=".tmp")
        os.close(fd)
        try:
            pd.DataFrame([row]).to_parquet(tmp, index=False)
            with open(tmp, "rb") as handle:
                os.fsync(handle.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return row


def make_row(point: Point, record: dict[str, Any], hashes: dict[str, str]) -> dict[str, Any]:
    """One results-table row of a computed point (see :meth:`PointCache.put`)."""
    row: dict[str, Any] = {
        "key": point.key,
        "status": record["status"],
        "error": record["error"],
        "target": point.target_id,
    }
    for name, value in point.design.items():
        row[f"design.{name}"] = value
    for name, value in point.model.items():
        row[f"model.{name}"] = value
    row["resolution"] = str(point.resolution)
    row["source"] = point.source
    for name in RESULT_FIELDS:
        value = record.get(name)
        row[name] = float("nan") if value is None else float(value)
    row["seconds"] = float(record.get("seconds") or 0.0)
    row["worker"] = record.get("worker") or ""
    row["traceback"] = record.get("traceback") or ""
    row["files"] = json.dumps(hashes, sort_keys=True)
    row["computed_at"] = datetime.now(UTC).isoformat(timespec="seconds")
    # unset design values (None: searched or the default) are NaN in the table
    for name, value in list(row.items()):
        if value is None:
            row[name] = float("nan")
    return row
