"""MT-SICS request/reply latency: driver → pty or loopback socket → balance simulator.

Measures the whole path a real weighing takes on the station (worker thread, pyserial,
line framing, parser), with the simulator answering ``SI`` at once.
"""

from __future__ import annotations

import asyncio
import statistics
import time

from pmt_lab.clock import VirtualClock
from pmt_lab.drivers.mt_sics import MettlerToledoBalance
from pmt_lab.drivers.transport import SerialTransport
from pmt_lab.simulators.balance import BalanceSimulator
from pmt_lab.simulators.server import InProcessTransport, serve_pty, serve_socket

N = 300


async def _latencies(kind: str) -> list[float]:
    sim = BalanceSimulator(VirtualClock(), seed=0)
    sim.place(1.0)
    server = None
    if kind == "in-process":
        driver = MettlerToledoBalance(InProcessTransport(sim))
    else:
        server = await (serve_pty(sim) if kind == "pty" else serve_socket(sim))
        driver = MettlerToledoBalance(SerialTransport(server.url))
    await driver.open()
    samples = []
    try:
        for _ in range(N):
            start = time.perf_counter()
            await driver.weigh_immediately()
            samples.append((time.perf_counter() - start) * 1000.0)
    finally:
        await driver.close()
        if server is not None:
            await server.close()
    return samples


def main() -> list[tuple[str, float, str]]:
    """Return (what, value, unit) rows."""
    rows: list[tuple[str, float, str]] = []
    for kind in ("pty", "socket", "in-process"):
        samples = asyncio.run(_latencies(kind))
        rows.append((f"SI round trip over {kind}, median of {N}", statistics.median(samples), "ms"))
        rows.append(
            (f"SI round trip over {kind}, 95th percentile", sorted(samples)[int(0.95 * N)], "ms")
        )
    return rows
