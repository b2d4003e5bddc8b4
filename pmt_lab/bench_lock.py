"""Who holds the bench: one controller at a time per station, others watch.

Every TUI — in a terminal or served to a browser — asks for the station's bench lock
before it opens the devices. The first one gets it and controls the bench; every other
one watches (it shows the runs from the database and refuses every action, saying who
holds the bench). The lock is an advisory ``flock`` on a file in the data folder, so the
operating system releases it when the holder's process ends, however it ends; the file
says who holds it (operator, where from, since when) for the others to show.

The holder also publishes what its Run screen shows (run, step, countdown, the prompt it
waits on) beside the lock every few seconds (:func:`publish`): watchers show the live
countdown from it, and ``pmt-lab status --json`` gives it to a lab dashboard.

Nothing here imports a user interface or opens a device.
"""

from __future__ import annotations

import datetime as dt
import fcntl
import json
import logging
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Holder:
    """Who holds a bench: what the watchers are told."""

    operator: str
    via: str
    """``terminal``, or ``browser 10.0.0.7``."""
    since: str
    """ISO time the bench was taken (UTC)."""
    pid: int

    def describe(self) -> str:
        """``ada (browser 10.0.0.7) since 22:31 UTC``."""
        try:
            since = dt.datetime.fromisoformat(self.since).strftime("%H:%M UTC")
        except ValueError:
            since = self.since
        return f"{self.operator} ({self.via}) since {since}"


def lock_path(data_dir: Path, station: str) -> Path:
    """The lock file of ``station`` in the data folder."""
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", station).strip("_") or "station"
    return data_dir / "bench" / f"{slug}.lock"


class BenchLock:
    """The bench lock of one station, held for the life of the process that takes it.

    Parameters
    ----------
    path
        The lock file (see :func:`lock_path`); its folder is created.
    operator
        Who takes the bench.
    via
        Where from (``terminal``, ``browser ADDRESS``).
    """

    def __init__(self, path: Path, operator: str, via: str) -> None:
        self.path = path
        self.operator = operator
        self.via = via
        self._file: IO[str] | None = None

    @property
    def held(self) -> bool:
        """Whether this process holds the bench."""
        return self._file is not None

    def acquire(self) -> bool:
        """Take the bench if nobody holds it; return whether this process holds it now."""
        if self._file is not None:
            return True
        self.path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(self.path, "a+", encoding="utf-8")  # noqa: SIM115 - held open on purpose
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            return False
        holder = Holder(
            self.operator,
            self.via,
            dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            os.getpid(),
        )
        handle.seek(0)
        handle.truncate()
        handle.write(json.dumps(holder.__dict__))
        handle.flush()
        self._file = handle
        logger.info("bench %s taken by %s (%s)", self.path.stem, self.operator, self.via)
        return True

    def holder(self) -> Holder | None:
        """Who holds the bench now (``None``: nobody, or unreadable)."""
        try:
            data = json.loads(self.path.read_text(encoding="utf-8") or "{}")
            return Holder(
                str(data["operator"]), str(data["via"]), str(data["since"]), int(data["pid"])
            )
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def held_by(self) -> str:
        """``held by ada (terminal) since 22:31 UTC`` for a watcher's messages."""
        holder = self.holder()
        return f"the bench is held by {holder.describe()}" if holder else "the bench is held"

    def release(self) -> None:
        """Let the bench go (also done by the operating system when the process ends)."""
        if self._file is None:
            return
        try:
            status_path(self.path).unlink(missing_ok=True)
            fcntl.flock(self._file.fileno(), fcntl.LOCK_UN)
        finally:
            self._file.close()
            self._file = None


#: A published status older than this (s) is stale: its publisher is gone.
STATUS_FRESH = 30.0


def status_path(lock: Path) -> Path:
    """Where the holder of ``lock`` publishes what its Run screen shows."""
    return lock.with_name(lock.stem + ".status.json")


def publish(path: Path, status: dict[str, Any]) -> None:
    """Write ``status`` (JSON-able) to ``path`` atomically, stamped with the time."""
    stamped = {**status, "published_unix": time.time()}
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(stamped), encoding="utf-8")
    os.replace(partial, path)


def read_published(path: Path, max_age: float = STATUS_FRESH) -> dict[str, Any] | None:
    """The status published at ``path`` if it is fresh, else ``None``."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    age = time.time() - float(data.get("published_unix", 0.0))
    return data if 0.0 <= age <= max_age else None


def live_status(data_dir: Path, station: str) -> dict[str, Any] | None:
    """The fresh status the holder of ``station``'s bench published (the real station's
    first, then the simulated one's), or ``None``."""
    for name in (station, f"{station} (simulated)"):
        published = read_published(status_path(lock_path(data_dir, name)))
        if published is not None:
            return published
    return None
