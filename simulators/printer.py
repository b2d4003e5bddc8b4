"""A resin printer that reads jobs from its USB folder, the way a Photon Mono 2 does.

It watches a folder (the "stick"), reads each new job with the same reader the station uses
(:func:`~pmt_lab.drivers.printer.anycubic.read_photon`, :func:`~pmt_lab.drivers.printer.sl1.
read_sl1`), refuses files it could not print — wrong extension for the machine, a resolution
other than its panel, anything malformed — and "exposes" an accepted job for the stored time
of each layer on its clock, recording what it exposed and for how long (the dry run checks
this). The real machine is started from its touchscreen; :meth:`PrinterSimulator.press_print`
is that tap, and :class:`PrinterConsole` offers it over a line protocol of our own (``LIST``,
``PRINT <file>``, ``STATUS``, ``LOG``) for standalone runs — the real printer has no such
channel.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from pmt_lab.clock import Clock
from pmt_lab.drivers.errors import PrinterError, PrinterFileError
from pmt_lab.drivers.printer.anycubic import read_photon
from pmt_lab.drivers.printer.sl1 import read_sl1
from pmt_lab.printers import PrinterProfile
from pmt_lab.simulators.faults import Fault, FaultPlan
from pmt_lab.simulators.server import Connection, LineDevice

logger = logging.getLogger(__name__)


Layer = tuple[float, NDArray[np.uint8], int, str]
"""One layer of a job: exposure time (s), panel image, lit pixels, image SHA-256."""


@dataclass(frozen=True)
class ExposedLayer:
    """One layer as the simulated LCD showed it."""

    index: int
    exposure_time: float
    """Stored exposure time in s."""
    lit_pixels: int
    image_sha256: str
    """SHA-256 of the decoded (resolution_y, resolution_x) uint8 pixels."""
    pixels: NDArray[np.uint8] | None = field(default=None, compare=False, repr=False)
    """The decoded panel image, shape (resolution_y, resolution_x), as the LCD showed it
    (what the film under it received; the film simulator morphs from it)."""


@dataclass(frozen=True)
class ExposureLog:
    """What the printer exposed, and for how long on its clock."""

    filename: str
    file_sha256: str
    started_at: datetime
    ended_at: datetime
    exposed_for: float
    """Clock seconds from the first layer's light-on to the last layer's light-off."""
    layers: tuple[ExposedLayer, ...]

    @property
    def planned_exposure(self) -> float:
        """Sum of the stored exposure times in s."""
        return sum(layer.exposure_time for layer in self.layers)


@dataclass(frozen=True)
class Rejection:
    """A file the printer refused, with the reason it would show."""

    filename: str
    code: str
    reason: str


class PrinterSimulator:
    """A simulated LCD printer watching a USB folder.

    Parameters
    ----------
    folder
        The folder standing for the USB stick.
    clock
        The printer's time.
    profile
        The machine simulated (its panel and native extension).
    faults
        ``BUSY`` refuses a print; ``DISCONNECT`` makes the stick unreadable.
    """

    def __init__(
        self,
        folder: Path | str,
        clock: Clock,
        profile: PrinterProfile,
        *,
        faults: FaultPlan | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.clock = clock
        self.profile = profile
        self.faults = faults or FaultPlan()
        self.state: Literal["idle", "exposing"] = "idle"
        self.current: str | None = None
        self.exposures: list[ExposureLog] = []
        self.rejections: list[Rejection] = []
        self.stopped: list[tuple[str, float]] = []
        """Prints stopped on the touchscreen: (file, clock seconds the LCD was lit)."""
        self._printing: asyncio.Task[object] | None = None
        self._seen: dict[str, float] = {}
        self.lit = asyncio.Event()
        """Set while the LCD is exposing (a refused file never sets it)."""

    def files(self) -> list[str]:
        """Job files on the stick the machine would list (its own extension; no temp files)."""
        if self.faults.is_active(Fault.DISCONNECT) or not self.folder.is_dir():
            return []
        suffixes = {f".{self.profile.file_format}", ".sl1"}
        return sorted(
            p.name
            for p in self.folder.iterdir()
            if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in suffixes
        )

    def load(self, filename: str) -> tuple[str, list[tuple[float, int, str]]]:
        """Read and check ``filename``; return its hash and (exposure, lit, pixel hash) per
        layer.

        Raises
        ------
        PrinterFileError
            The printer would refuse the file (``code`` says why).
        """
        digest, images = self._read(filename)
        return digest, [(exposure, lit, pixel_hash) for exposure, _, lit, pixel_hash in images]

    def panel_image(self, filename: str) -> NDArray[np.uint8]:
        """The first layer of ``filename`` as the panel would show it (resolution_y,
        resolution_x); what a film exposed from this file received.

        Raises
        ------
        PrinterFileError
            The file is unreadable or one the printer refuses.
        """
        return self._read(filename)[1][0][1]

    def _read(self, filename: str) -> tuple[str, list[Layer]]:
        """The file's hash and each layer's (exposure time in s, decoded panel image, lit
        pixels, image hash): the whole read, run on a worker thread when printing."""
        digest, images = self._decode(filename)
        return digest, [
            (
                exposure,
                image,
                int(np.count_nonzero(image)),
                hashlib.sha256(image.tobytes()).hexdigest(),
            )
            for exposure, image in images
        ]

    def _decode(self, filename: str) -> tuple[str, list[tuple[float, NDArray[np.uint8]]]]:
        path = self.folder / filename
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise PrinterFileError(f"cannot read {filename}: {exc}", "READ") from None
        digest = hashlib.sha256(data).hexdigest()
        if path.suffix.lower() == ".sl1":
            job = read_sl1(data)
            self._check_resolution(job.resolution_x, job.resolution_y)
            return digest, [
                # numFade bottom layers (at least the first, as PrusaSlicer's printer does)
                (
                    job.bottom_exposure_time
                    if i < max(job.bottom_layers, 1)
                    else job.exposure_time,
                    image,
                )
                for i, image in enumerate(job.layers)
            ]
        photon = read_photon(data)
        self._check_resolution(photon.resolution_x, photon.resolution_y)
        if photon.version > {"pm3n": 517, "pwmb": 517}.get(self.profile.file_format, 516):
            raise PrinterFileError(f"file version {photon.version} is too new", "VERSION")
        # Decoded as the reader validated it: what UVtools tolerates (bytes after a layer's
        # image, a cut final run) is accepted, and already logged as a warning.
        return digest, [
            (layer.exposure_time, photon.layer_image(i)) for i, layer in enumerate(photon.layers)
        ]

    def _check_resolution(self, width: int, height: int) -> None:
        if (width, height) != (self.profile.resolution_x, self.profile.resolution_y):
            raise PrinterFileError(
                f"resolution mismatch: file {width} × {height}, panel "
                f"{self.profile.resolution_x} × {self.profile.resolution_y}",
                "RESOLUTION",
            )

    async def press_print(self, filename: str) -> ExposureLog:
        """The operator's tap on Print: check the file, expose every layer, log it.

        Raises
        ------
        PrinterError
            ``BUSY`` while exposing (or injected), ``NO_FILE`` when not on the stick,
            or a :class:`PrinterFileError` for a file the printer refuses (also recorded in
            :attr:`rejections`).
        """
        if self.state != "idle" or self.faults.take(Fault.BUSY):
            raise PrinterError("printer busy", "BUSY")
        if filename not in self.files():
            raise PrinterError(f"{filename} is not on the USB stick", "NO_FILE")
        try:
            # reading and decoding a panel-sized job takes tens of ms: not on the event loop
            digest, images = await asyncio.to_thread(self._read, filename)
        except PrinterFileError as exc:
            self.rejections.append(Rejection(filename, exc.code or "FILE", exc.detail))
            logger.info("[printer-sim] refused %s: %s", filename, exc.detail)
            raise
        self.state, self.current = "exposing", filename
        self._printing = asyncio.current_task()
        self.lit.set()
        try:
            started_at, t0 = self.clock.now(), self.clock.monotonic()
            exposed = []
            for i, (exposure, image, lit, pixel_hash) in enumerate(images):
                try:
                    await self.clock.sleep(exposure)
                except asyncio.CancelledError:
                    lit_for = self.clock.monotonic() - t0
                    self.stopped.append((filename, lit_for))
                    logger.info("[printer-sim] print of %s stopped after %.3f s", filename, lit_for)
                    raise
                exposed.append(ExposedLayer(i, exposure, lit, pixel_hash, image))
            log = ExposureLog(
                filename=filename,
                file_sha256=digest,
                started_at=started_at,
                ended_at=self.clock.now(),
                exposed_for=self.clock.monotonic() - t0,
                layers=tuple(exposed),
            )
        finally:
            self.state, self.current = "idle", None
            self._printing = None
            self.lit.clear()
        self.exposures.append(log)
        logger.info("[printer-sim] exposed %s for %.3f s", filename, log.exposed_for)
        return log

    async def stop(self) -> bool:
        """The operator's tap on Stop: the LCD goes dark at once; return whether a print
        was running."""
        task = self._printing
        if task is None or task.done():
            return False
        task.cancel()
        await asyncio.wait({task})
        return True

    async def watch(self, *, auto_print: bool = False, poll: float = 1.0) -> None:
        """Poll the folder forever (cancel to stop); with ``auto_print`` print each new file
        once, as if the operator pressed Print straight away."""
        while True:
            for name in self.files():
                try:
                    mtime = (self.folder / name).stat().st_mtime
                except OSError:
                    continue
                if self._seen.get(name) == mtime:
                    continue
                self._seen[name] = mtime
                logger.info("[printer-sim] new file on stick: %s", name)
                if auto_print and self.state == "idle":
                    try:
                        await self.press_print(name)
                    except PrinterError:
                        pass
            await self.clock.sleep(poll)
            await asyncio.sleep(0)


class PrinterConsole(LineDevice):
    """A simulator-only text console standing in for the touchscreen (``\\n`` framed).

    ``LIST`` → ``FILE <name>`` lines then ``OK``; ``PRINT <name>`` → ``OK`` when the
    exposure starts (``DONE <name> <seconds>`` when it ends) or ``ERROR <code> <reason>``;
    ``STATUS`` → ``STATUS idle`` / ``STATUS exposing <name>``; ``LOG`` → one ``EXPOSED`` line
    per exposure, then ``OK``.
    """

    terminator = b"\n"

    def __init__(self, printer: PrinterSimulator) -> None:
        self.printer = printer
        self._tasks: set[asyncio.Task[None]] = set()

    async def _line(self, conn: Connection, text: str) -> None:
        await conn.write(text.encode("utf-8") + b"\n")

    async def handle(self, line: bytes, conn: Connection) -> None:
        """Answer one console command."""
        text = line.decode("utf-8", errors="replace").strip()
        command, _, arg = text.partition(" ")
        command = command.upper()
        if command == "LIST":
            for name in self.printer.files():
                await self._line(conn, f"FILE {name}")
            await self._line(conn, "OK")
        elif command == "STATUS":
            current = f" {self.printer.current}" if self.printer.current else ""
            await self._line(conn, f"STATUS {self.printer.state}{current}")
        elif command == "LOG":
            for log in self.printer.exposures:
                await self._line(
                    conn, f"EXPOSED {log.filename} {log.exposed_for:.3f} {log.file_sha256}"
                )
            await self._line(conn, "OK")
        elif command == "PRINT" and arg:
            await self._print(arg, conn)
        else:
            await self._line(conn, "ERROR SYNTAX unknown command")

    async def _print(self, name: str, conn: Connection) -> None:
        printer = self.printer
        if printer.state != "idle":
            await self._line(conn, "ERROR BUSY printer busy")
            return
        if name not in printer.files():
            await self._line(conn, f"ERROR NO_FILE {name} is not on the USB stick")
            return
        try:
            printer.load(name)
        except PrinterFileError as exc:
            printer.rejections.append(Rejection(name, exc.code or "FILE", exc.detail))
            await self._line(conn, f"ERROR {exc.code} {exc.detail}")
            return
        await self._line(conn, "OK")

        async def run() -> None:
            try:
                log = await printer.press_print(name)
                await self._line(conn, f"DONE {name} {log.exposed_for:.3f}")
            except PrinterError as exc:
                await self._line(conn, f"ERROR {exc.code} {exc.detail}")

        task = asyncio.create_task(run())
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
