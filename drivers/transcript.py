"""Record a driver's traffic with a real instrument and replay it in tests.

:class:`RecordingTransport` wraps any transport and appends every write and every read to a
JSON-lines file (bytes as hex, so nothing is lost). :func:`load_script` turns a recording into
``(sent, reply)`` steps for :class:`~pmt_lab.drivers.transport.ScriptedTransport`, so a session
captured on the lab's own balance becomes a test of the driver — and, replayed against the
simulator, a check that the simulator has not drifted from the hardware.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from pmt_lab.drivers.errors import TransportError
from pmt_lab.drivers.transport import Step, Transport


class RecordingTransport(Transport):
    """A transport that records what passes through ``inner``.

    Parameters
    ----------
    inner
        The real transport.
    path
        JSON-lines file to append to (created if missing).
    """

    def __init__(self, inner: Transport, path: Path | str) -> None:
        super().__init__(inner.name)
        self.inner = inner
        self.path = Path(path)
        self._t0 = time.monotonic()

    def _record(self, kind: str, data: bytes) -> None:
        entry = {"t": round(time.monotonic() - self._t0, 6), kind: data.hex()}
        with self.path.open("a", encoding="utf-8") as handle:
            handle.write(json.dumps(entry) + "\n")

    @property
    def is_open(self) -> bool:
        """Whether the inner transport is open."""
        return self.inner.is_open

    async def open(self) -> None:
        """Open the inner transport."""
        await self.inner.open()

    async def close(self) -> None:
        """Close the inner transport."""
        await self.inner.close()

    async def write(self, data: bytes) -> None:
        """Record and send."""
        self._record("sent", data)
        await self.inner.write(data)

    async def read_until(self, terminator: bytes, timeout: float) -> bytes:
        """Read and record (a timeout is recorded as an empty reply)."""
        try:
            data = await self.inner.read_until(terminator, timeout)
        except TransportError:
            self._record("received", b"")
            raise
        self._record("received", data)
        return data

    async def discard_input(self) -> bytes:
        """Drop and record stale input."""
        dropped = await self.inner.discard_input()
        if dropped:
            self._record("discarded", dropped)
        return dropped


def load_script(path: Path | str) -> list[Step]:
    """Turn a recording into ``(sent, reply)`` steps: each write with every byte read after it
    until the next write.

    Raises
    ------
    ValueError
        The file is not a recording, or bytes were received before anything was sent.
    """
    steps: list[tuple[bytes, bytes]] = []
    for number, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
            if "sent" in entry:
                steps.append((bytes.fromhex(entry["sent"]), b""))
            elif "received" in entry:
                if not steps:
                    raise ValueError("bytes received before anything was sent")
                sent, reply = steps[-1]
                steps[-1] = (sent, reply + bytes.fromhex(entry["received"]))
            elif "discarded" not in entry:
                raise ValueError("unknown entry")
        except (json.JSONDecodeError, TypeError, AttributeError, ValueError) as exc:
            raise ValueError(f"{path}:{number}: not a transcript line ({exc})") from None
    return list(steps)
