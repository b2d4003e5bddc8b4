"""A Mitutoyo USB-ITN caliper readout on a virtual COM port (``1\\r`` → ``01A+00012.34\\r``).

The part being measured is a callable giving its true length in mm; each reading adds the
operator's placement scatter (seeded, σ 0.01 mm, *assumed*) and rounds to the caliper's 0.01 mm
resolution. ``BUSY`` answers status ``B`` without a value (a simulator choice: the real
cable's non-``A`` statuses are unverified).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pmt_lab.simulators.faults import Fault, FaultPlan
from pmt_lab.simulators.server import Connection, LineDevice


class CaliperSimulator(LineDevice):
    """A simulated USB-ITN readout.

    Parameters
    ----------
    length
        True length in mm of what is between the jaws.
    scatter
        Standard deviation of the placement error in mm.
    """

    terminator = b"\r"

    def __init__(
        self,
        length: Callable[[], float] | float = 20.0,
        *,
        scatter: float = 0.01,
        seed: int = 0,
        faults: FaultPlan | None = None,
    ) -> None:
        if callable(length):
            self.length: Callable[[], float] = length
        else:
            fixed = float(length)
            self.length = lambda: fixed
        self.scatter = scatter
        self.rng = np.random.default_rng(seed)
        self.faults = faults or FaultPlan()

    async def handle(self, line: bytes, conn: Connection) -> None:
        """Answer a reading request."""
        if self.faults.take(Fault.DISCONNECT):
            conn.close()
            return
        if self.faults.take(Fault.TIMEOUT) or line.strip() != b"1":
            return  # the cable ignores anything but a request
        if self.faults.take(Fault.GARBAGE):
            await conn.write(self.rng.integers(0, 256, 8, dtype=np.uint8).tobytes() + b"\r")
            return
        if self.faults.take(Fault.BUSY):
            await conn.write(b"01B\r")
            return
        value = round(self.length() + float(self.rng.normal(0.0, self.scatter)), 2)
        await conn.write(f"01A{value:+09.2f}\r".encode("ascii"))
