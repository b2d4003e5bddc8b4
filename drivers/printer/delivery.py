"""Deliver a job file to the printer's USB stick (or a USB-gadget folder), atomically.

Write to a hidden temporary file in the target folder, fsync it, rename it over the final
name, fsync the folder, then read the file back and compare its SHA-256: a stick pulled
mid-write never leaves a truncated job under the real name, and a stick that lies about
writes is caught before the operator walks to the printer.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

from pmt_lab.drivers.errors import PrinterError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DeliveryReceipt:
    """What was delivered, for the record.

    Attributes
    ----------
    path
        Final file on the stick.
    sha256
        Hex digest of the bytes written and read back.
    size
        Bytes.
    """

    path: Path
    sha256: str
    size: int


def sha256_hex(data: bytes) -> str:
    """SHA-256 hex digest of ``data``."""
    return hashlib.sha256(data).hexdigest()


def deliver(data: bytes, folder: Path | str, filename: str) -> DeliveryReceipt:
    """Write ``data`` as ``folder/filename`` atomically and verify it by reading it back.

    Parameters
    ----------
    data
        The job file's bytes.
    folder
        Mounted USB stick or gadget folder; must exist.
    filename
        A bare file name (no folders), e.g. ``sample-12.pm3n``.

    Raises
    ------
    PrinterError
        Code ``DELIVERY``: the folder is missing or not writable, the write failed, or the
        read-back differs.
    """
    target_dir = Path(folder)
    if Path(filename).name != filename or filename in ("", ".", ".."):
        raise PrinterError(f"file name {filename!r} must not contain folders", "DELIVERY")
    if not target_dir.is_dir():
        raise PrinterError(f"USB folder {target_dir} does not exist (stick mounted?)", "DELIVERY")
    final = target_dir / filename
    temp = target_dir / f".{filename}.{os.getpid()}.tmp"
    digest = sha256_hex(data)
    try:
        with open(temp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temp, final)
        _fsync_dir(target_dir)
        back = final.read_bytes()
    except OSError as exc:
        temp.unlink(missing_ok=True)
        raise PrinterError(f"cannot write {final}: {exc.strerror or exc}", "DELIVERY") from None
    if sha256_hex(back) != digest:
        raise PrinterError(
            f"read-back of {final} differs from what was written ({len(back)} of {len(data)} "
            "bytes); replace the stick",
            "DELIVERY",
        )
    logger.info("[printer] delivered %s (%d bytes, sha256 %s)", final, len(data), digest[:12])
    return DeliveryReceipt(final, digest, len(data))


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # some file systems (FAT via some drivers) refuse to open folders
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
