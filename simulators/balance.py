"""The balance's side of MT-SICS level 0/1, with a swelling film on the pan.

Speaks the bytes of :mod:`pmt_lab.drivers.mt_sics` (research/hardware.md §3.1): ``SI``
answers with ID ``S``, ``@`` answers ``I4 A "<SN>"``, ``I0`` lists every command. The load is
whatever is placed (:meth:`BalanceSimulator.place`), plus a damped settling transient after
placement, Gaussian noise (seeded) and rounding to the readability. ``S`` waits on the
simulator's clock until the display is stable, or answers ``S I`` after the balance's
stability timeout. Faults come from a :class:`~pmt_lab.simulators.faults.FaultPlan`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pmt_lab.clock import Clock
from pmt_lab.simulators.faults import Fault, FaultPlan
from pmt_lab.simulators.physics import Settling, SwellingFilm
from pmt_lab.simulators.server import Connection, LineDevice

logger = logging.getLogger(__name__)

Load = Callable[[float], float]
"""Mass in g on the pan as a function of clock time in s."""

COMMANDS = {
    "@": 0,
    "I0": 0,
    "I1": 0,
    "I2": 0,
    "I3": 0,
    "I4": 0,
    "S": 0,
    "SI": 0,
    "SIR": 0,
    "Z": 0,
    "ZI": 1,
    "T": 1,
    "TI": 1,
    "TA": 1,
    "TAC": 1,
    "C": 1,
}
"""Commands the simulated balance lists in ``I0``, with their MT-SICS level."""


@dataclass
class BalanceSimConfig:
    """Parameters of the simulated balance (an analytical 0.1 mg balance).

    Attributes
    ----------
    model, capacity, serial_number, firmware
        Identity reported by ``I2``/``I3``/``I4``; capacity in g.
    readability
        Display resolution in g.
    noise
        Standard deviation of the reading in g.
    stability_band
        The display counts as stable when the settling error is below this, in g.
    stability_timeout
        How long ``S`` waits for stability before answering ``S I``, in s.
    stream_interval
        Seconds between ``SIR`` readings.
    """

    model: str = "SIM205"
    capacity: float = 220.0
    serial_number: str = "SIM0000001"
    firmware: str = "1.00 pmt-lab-sim"
    readability: float = 0.0001
    noise: float = 0.00003
    stability_band: float = 0.0002
    stability_timeout: float = 10.0
    stream_interval: float = 0.1


class BalanceSimulator(LineDevice):
    """A simulated MT-SICS balance.

    Parameters
    ----------
    clock
        The simulator's time (a :class:`~pmt_lab.clock.VirtualClock` in tests).
    seed
        Seed of the noise and garbage generator.
    config
        Balance parameters.
    faults
        Active faults (shared with whoever injects them).
    settling
        Transient after a placement.
    """

    terminator = b"\r\n"

    def __init__(
        self,
        clock: Clock,
        *,
        seed: int = 0,
        config: BalanceSimConfig | None = None,
        faults: FaultPlan | None = None,
        settling: Settling | None = None,
    ) -> None:
        self.clock = clock
        self.config = config or BalanceSimConfig()
        self.faults = faults or FaultPlan()
        self.settling = settling or Settling()
        self.rng = np.random.default_rng(seed)
        self._load: Load = lambda t: 0.0
        self._placed_at = -1e9
        self.zero_offset = 0.0
        self.tare_mass = 0.0
        self.commands_seen: list[str] = []
        self._stream: asyncio.Task[None] | None = None

    # ------------------------------------------------------------ the lab side

    def place(self, load: Load | float) -> None:
        """Put a load on the pan: a mass in g, or a function of clock time."""
        if callable(load):
            self._load = load
        else:
            mass = float(load)
            self._load = lambda t: mass
        self._placed_at = self.clock.monotonic()

    def place_film(self, film: SwellingFilm) -> None:
        """Put a swelling film on the pan; its mass follows :meth:`SwellingFilm.mass`."""
        self.place(film.mass)

    def remove(self) -> None:
        """Empty the pan."""
        self.place(0.0)

    # ------------------------------------------------------------ physics

    def gross(self, t: float | None = None) -> float:
        """True load plus settling error in g at clock time ``t`` (no noise)."""
        now = self.clock.monotonic() if t is None else t
        return self._load(now) + self.settling.error(now - self._placed_at)

    def is_stable(self, t: float | None = None) -> bool:
        """True when the settling transient is within the stability band."""
        if self.faults.is_active(Fault.NEVER_STABLE):
            return False
        now = self.clock.monotonic() if t is None else t
        envelope = self.settling.amplitude * np.exp(
            -(now - self._placed_at) / self.settling.time_constant
        )
        return bool(envelope < self.config.stability_band)

    def _display(self) -> float:
        noisy = self.gross() + self.rng.normal(0.0, self.config.noise)
        net = noisy - self.zero_offset - self.tare_mass
        step = self.config.readability
        return float(np.round(net / step) * step)

    def _weight_line(self, ident: str, stable: bool) -> str:
        return f"{ident} {'S' if stable else 'D'} {self._display():10.4f} g"

    def _over_under(self) -> str | None:
        if self.faults.is_active(Fault.OVERLOAD):
            return "+"
        load = self._load(self.clock.monotonic())
        if load > self.config.capacity:
            return "+"
        if load - self.zero_offset < -0.1 * self.config.capacity:
            return "-"
        return None

    async def _wait_stable(self) -> bool:
        deadline = self.clock.monotonic() + self.config.stability_timeout
        if self.faults.is_active(Fault.NEVER_STABLE):
            await self.clock.sleep(self.config.stability_timeout)
            return False
        remaining_settle = self.settling.settle_time(self.config.stability_band) - (
            self.clock.monotonic() - self._placed_at
        )
        if remaining_settle > 0:
            if self.clock.monotonic() + remaining_settle > deadline:
                await self.clock.sleep(self.config.stability_timeout)
                return False
            await self.clock.sleep(remaining_settle + 1e-6)
        return True

    # ------------------------------------------------------------ the wire side

    async def _send(self, conn: Connection, text: str) -> None:
        await conn.write(text.encode("ascii") + b"\r\n")

    async def _stop_stream(self) -> None:
        if self._stream is not None:
            self._stream.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._stream
            self._stream = None

    async def end_session(self, conn: Connection) -> None:
        """Stop ``SIR`` streaming when the connection ends."""
        await self._stop_stream()

    async def _stream_readings(self, conn: Connection) -> None:
        while not conn.closed:
            status = self._over_under()
            if status:
                await self._send(conn, f"S {status}")
            else:
                await self._send(conn, self._weight_line("S", self.is_stable()))
            await self.clock.sleep(self.config.stream_interval)
            # A virtual clock does not wait: pace the stream on wall time too, so a
            # reader is never flooded.
            await asyncio.sleep(0.002)

    async def handle(self, line: bytes, conn: Connection) -> None:
        """Answer one MT-SICS command."""
        await self._stop_stream()
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            await self._send(conn, "ET")
            return
        self.commands_seen.append(text)
        if self.faults.take(Fault.DISCONNECT):
            logger.info("[balance-sim] fault: disconnect")
            conn.close()
            return
        if self.faults.take(Fault.TIMEOUT):
            logger.info("[balance-sim] fault: no reply to %r", text)
            return
        if self.faults.take(Fault.GARBAGE):
            noise = self.rng.integers(0, 256, size=int(self.rng.integers(3, 24)), dtype=np.uint8)
            await conn.write(noise.tobytes().replace(b"\r\n", b"") + b"\r\n")
            return
        parts = text.split(" ")
        command, args = parts[0], parts[1:]
        if command not in COMMANDS:
            await self._send(conn, "ES")
            return
        if args and command != "@":
            await self._send(conn, "ES")
            return
        if self.faults.take(Fault.BUSY) and command not in ("@", "I4"):
            await self._send(conn, f"{'S' if command == 'SI' else command} I")
            return
        await self._dispatch(command, conn)

    async def _dispatch(self, command: str, conn: Connection) -> None:
        cfg = self.config
        if command == "@":
            self.tare_mass = 0.0
            await self._send(conn, f'I4 A "{cfg.serial_number}"')
        elif command == "I0":
            items = list(COMMANDS.items())
            for i, (name, level) in enumerate(items):
                status = "A" if i == len(items) - 1 else "B"
                await self._send(conn, f'I0 {status} {level} "{name}"')
        elif command == "I1":
            await self._send(conn, 'I1 A "01" "2.20" "2.20" "" ""')
        elif command == "I2":
            await self._send(conn, f'I2 A "{cfg.model} {cfg.capacity:.4f} g"')
        elif command == "I3":
            await self._send(conn, f'I3 A "{cfg.firmware}"')
        elif command == "I4":
            await self._send(conn, f'I4 A "{cfg.serial_number}"')
        elif command in ("S", "SI"):
            await self._weigh(command, conn)
        elif command == "SIR":
            self._stream = asyncio.create_task(self._stream_readings(conn))
        elif command in ("Z", "ZI", "T", "TI"):
            await self._zero_or_tare(command, conn)
        elif command == "TA":
            await self._send(conn, f"TA A {self.tare_mass:10.4f} g")
        elif command == "TAC":
            self.tare_mass = 0.0
            await self._send(conn, "TAC A")
        elif command == "C":
            # Streaming was already stopped on arrival; nothing else is ever pending here.
            await self._send(conn, "C B")
            await self._send(conn, "C A")

    async def _weigh(self, command: str, conn: Connection) -> None:
        status = self._over_under()
        if status:
            await self._send(conn, f"S {status}")
            return
        if command == "SI":
            await self._send(conn, self._weight_line("S", self.is_stable()))
            return
        if not await self._wait_stable():
            await self._send(conn, "S I")
            return
        await self._send(conn, self._weight_line("S", True))

    async def _zero_or_tare(self, command: str, conn: Connection) -> None:
        status = self._over_under()
        if status:
            await self._send(conn, f"{command} {status}")
            return
        immediate = command.endswith("I")
        stable = self.is_stable()
        if not immediate:
            if not await self._wait_stable():
                await self._send(conn, f"{command} I")
                return
            stable = True
        gross = self.gross()
        if command.startswith("Z"):
            self.zero_offset = gross
            self.tare_mass = 0.0
            await self._send(conn, "Z A" if command == "Z" else f"ZI {'S' if stable else 'D'}")
            return
        self.tare_mass = gross - self.zero_offset
        flag = "S" if stable else "D"
        await self._send(conn, f"{command} {flag} {self.tare_mass:10.4f} g")
