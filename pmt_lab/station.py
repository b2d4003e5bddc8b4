"""Composition root: the station's devices, built from config, real or simulated.

This is the one place that chooses between real instruments and simulators. A real
station reaches each instrument at the URL in its config section; a simulated one starts
the simulators (each device's side of the same wire protocol) on a pty or a loopback
socket and connects the *same* drivers to them, so every driver line that runs at the
bench also runs in a dry run.

The objects here adapt the drivers to what the PMT protocol asks of its devices
(:mod:`pmt_lab.protocols.pmt_devices`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import tempfile
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from pmt_lab.clock import Clock, VirtualClock
from pmt_lab.config import Settings
from pmt_lab.db import Database
from pmt_lab.db.repository import Actor
from pmt_lab.drivers.balance import WeightReading
from pmt_lab.drivers.connect import balance_from_config, lamp_from_config, radiometer_from_config
from pmt_lab.drivers.dc2200 import ThorlabsDC2200
from pmt_lab.drivers.errors import DeviceError
from pmt_lab.drivers.mt_sics import MettlerToledoBalance
from pmt_lab.drivers.pm100 import ThorlabsPM100
from pmt_lab.drivers.printer.delivery import deliver
from pmt_lab.drivers.printer.job import build_job
from pmt_lab.errors import BadInputError
from pmt_lab.folders import make_dirs
from pmt_lab.printers import PrinterProfile, get_profile
from pmt_lab.protocols.pmt_devices import JobDelivery
from pmt_lab.records import store_evaluation

if TYPE_CHECKING:
    from pmt_lab.simulators.bench import SimulatedBench

logger = logging.getLogger(__name__)


T = TypeVar("T")


async def with_reconnect(driver: Any, call: Callable[[], Awaitable[T]]) -> T:
    """Run ``call``; if the device was lost, reconnect once and run it again."""
    try:
        return await call()
    except DeviceError as exc:
        if not exc.is_disconnected:
            raise
        logger.warning("[%s] lost (%s): reconnecting", exc.device or "device", exc)
        await driver.reconnect()
        return await call()


class StationBalance:
    """The balance as the protocol uses it.

    On a virtual clock the await on the balance lets simulated time run, since the
    simulator settles on that clock.
    """

    def __init__(self, driver: MettlerToledoBalance, clock: Clock) -> None:
        self.driver = driver
        self.clock = clock

    async def weigh(self, timeout: float | None = None) -> WeightReading:  # noqa: ASYNC109
        """Return the next stable reading in g."""

        async def weigh() -> WeightReading:
            if isinstance(self.clock, VirtualClock):
                async with self.clock.waiting():
                    return await self.driver.weigh(timeout)
            return await self.driver.weigh(timeout)

        return await with_reconnect(self.driver, weigh)


class StationLamp:
    """The post-cure lamp: on at the configured LED current, off verified."""

    def __init__(self, driver: ThorlabsDC2200, current: float) -> None:
        self.driver = driver
        self.current = current

    async def switch_on(self) -> None:
        """Set the LED current, then switch the output on."""

        async def on() -> None:
            await self.driver.set_current(self.current)
            await self.driver.set_output(True)

        await with_reconnect(self.driver, on)

    async def switch_off(self) -> None:
        """Switch the output off and verify it by reading back.

        If that cannot be confirmed the controller is reconnected and asked again; a
        second failure is raised (the operator must switch it off by hand).
        """
        try:
            await self.driver.safe_state()
        except DeviceError as exc:
            logger.warning("[lamp] safe state not confirmed (%s): reconnecting", exc)
            await self.driver.reconnect()
            await self.driver.safe_state()


class StationRadiometer:
    """The power meter at the film plane, read as irradiance."""

    def __init__(self, driver: ThorlabsPM100) -> None:
        self.driver = driver

    async def irradiance(self) -> float:
        """Return the irradiance in mW/cm²."""
        return (await with_reconnect(self.driver, self.driver.read)).irradiance


class StationPrinter:
    """The LCD printer: turns the sample's bitmap into a job and puts it on the stick.

    Parameters
    ----------
    profile
        The printer's profile (resolution, pitch, mirroring, file format).
    usb_folder
        The mounted stick.
    bitmap : (resolution_y, resolution_x) bool
        What the LCD shows, as seen from above (True = expose).
    name
        Job file stem.
    """

    def __init__(
        self,
        profile: PrinterProfile,
        usb_folder: Path,
        bitmap: NDArray[np.bool_] | None,
        name: str = "pmt",
    ) -> None:
        self.profile = profile
        self.usb_folder = usb_folder
        self.bitmap = bitmap
        self.name = name

    async def deliver_job(self, exposure: float) -> JobDelivery:
        """Write the job atomically to the stick, read it back, and describe it."""
        if self.bitmap is None:
            raise BadInputError("no exposure bitmap for this sample: give the run a design")
        # encoding a panel-sized layer takes tens of ms: off the event loop, like the write
        job = await asyncio.to_thread(build_job, self.profile, self.bitmap, exposure, self.name)
        receipt = await asyncio.to_thread(deliver, job.data, self.usb_folder, job.filename)
        return JobDelivery(
            receipt.path.name,
            receipt.sha256,
            exposure,
            self.profile.key,
            self.profile.pixel_pitch_x,
            self.profile.pixel_pitch_y,
        )

    async def stop_exposure(self) -> bool:
        """A USB-stick printer is started and stopped on its touchscreen only: the
        station cannot stop it, so the operator is asked to (returns ``False``)."""
        return False


@dataclass
class DeviceStatus:
    """One device as the Station screen and ``status`` show it."""

    name: str
    url: str
    simulated: bool
    detail: str = ""


@dataclass
class Station:
    """A station's devices on one clock; an async context manager that leaves them safe."""

    clock: Clock
    balance: StationBalance
    lamp: StationLamp
    radiometer: StationRadiometer
    printer: StationPrinter
    simulated: bool
    devices: list[DeviceStatus] = field(default_factory=list)
    bench: SimulatedBench | None = None
    """The simulated bench (simulators and their drivers); ``None`` at a real station."""
    evaluator: StationEvaluator | None = None
    """Scores scans of the run's sample, once the run knows its sample and target."""
    _stack: contextlib.AsyncExitStack = field(default_factory=contextlib.AsyncExitStack)

    async def safe_state(self) -> None:
        """Lamp off, verified (must succeed); then balance and radiometer idle (best effort).

        A lost lamp controller is reconnected to switch it off; if that fails the error
        tells the operator to switch it off at the controller.
        """
        await self.lamp.switch_off()
        for name, driver in (
            ("balance", self.balance.driver),
            ("radiometer", self.radiometer.driver),
        ):
            try:
                await driver.safe_state()
            except DeviceError as exc:  # no hazard there: note it and go on
                logger.warning("[%s] not idle: %s", name, exc)

    async def aclose(self) -> None:
        """Leave every device safe and disconnect."""
        try:
            await self.safe_state()
        finally:
            await self._stack.aclose()

    async def __aenter__(self) -> Station:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()


async def _opened(stack: contextlib.AsyncExitStack, driver: Any) -> Any:
    await driver.open()
    stack.push_async_callback(driver.close)
    return driver


async def open_real_station(
    settings: Settings, clock: Clock, bitmap: NDArray[np.bool_] | None = None
) -> Station:
    """Connect to the instruments named in the config (every device must be real)."""
    stack = contextlib.AsyncExitStack()
    try:
        balance = await _opened(stack, balance_from_config(settings.balance))
        lamp = await _opened(stack, lamp_from_config(settings.lamp))
        radiometer = await _opened(stack, radiometer_from_config(settings.radiometer))
    except BaseException:
        await stack.aclose()
        raise
    folder = settings.printer.usb_folder
    if folder is None:
        await stack.aclose()
        raise BadInputError("printer.usb_folder is not set: where is the printer's USB stick?")
    profile = get_profile(settings.printer.profile)
    devices = [
        DeviceStatus("balance", settings.balance.url, False),
        DeviceStatus("lamp", settings.lamp.url, False),
        DeviceStatus("radiometer", settings.radiometer.url, False),
        DeviceStatus("printer", str(folder), False, profile.key),
    ]
    return Station(
        clock,
        StationBalance(balance, clock),
        StationLamp(lamp, settings.lamp.current),
        StationRadiometer(radiometer),
        StationPrinter(profile, folder, bitmap),
        False,
        devices,
        None,
        _stack=stack,
    )


@contextlib.asynccontextmanager
async def simulated_station(
    settings: Settings,
    clock: Clock,
    *,
    usb_folder: Path | None = None,
    bitmap: NDArray[np.bool_] | None = None,
) -> AsyncIterator[Station]:
    """Start the simulated bench, connect the real drivers to it, yield the station.

    The drivers are the production classes speaking their wire protocols to the
    simulators (:func:`pmt_lab.simulators.bench.build_bench`); seeds and faults come from
    each config section. The printer simulator reads the USB folder the station writes
    to (a temporary one by default).
    """
    from pmt_lab.simulators.bench import build_bench

    async with contextlib.AsyncExitStack() as stack:
        if usb_folder is None:
            usb_folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="pmt-usb-")))
        make_dirs(usb_folder)
        bench = build_bench(settings, clock, usb_folder=usb_folder)
        await bench.open()
        stack.push_async_callback(bench.close)
        profile = get_profile(settings.printer.profile)
        devices = [
            DeviceStatus("balance", "sim", True, "MT-SICS simulator"),
            DeviceStatus("lamp", "sim", True, "DC2200 simulator (405 nm LED model)"),
            DeviceStatus("radiometer", "sim", True, "PM100 simulator on the lamp model"),
            DeviceStatus("printer", str(usb_folder), True, f"{profile.key} simulator"),
        ]
        station = Station(
            clock,
            StationBalance(bench.balance, clock),
            StationLamp(bench.lamp, settings.lamp.current),
            StationRadiometer(bench.radiometer),
            StationPrinter(profile, usb_folder, bitmap),
            True,
            devices,
            bench,
        )
        try:
            yield station
        finally:
            await station.safe_state()


class StationEvaluator:
    """Evaluates a sample's scan against its design's target and stores both.

    Parameters
    ----------
    db
        The sample database (scan, evaluation rows and files in its file store).
    sample_id
        The sample the scan belongs to.
    target
        A built-in target name or a target mesh file.
    actor
        Operator and station recorded with the rows.
    """

    def __init__(self, db: Database, sample_id: int, target: str, actor: Actor) -> None:
        self.db = db
        self.sample_id = sample_id
        self.target = target
        self.actor = actor

    async def evaluate_scan(self, path: str) -> dict[str, object]:
        """Import, evaluate and store (on a worker thread); return the summary."""
        return await asyncio.to_thread(self._evaluate, path)

    def _evaluate(self, path: str) -> dict[str, object]:
        from pmt_lab.design.targets import BUILTIN_TARGETS, builtin_mesh
        from pmt_lab.evaluation import evaluate
        from pmt_lab.evaluation.maps import write_outputs

        target: Any = self.target
        if self.target in BUILTIN_TARGETS:
            target = builtin_mesh(self.target)
        result = evaluate(path, target)
        with tempfile.TemporaryDirectory() as tmp:
            files = write_outputs(result, tmp)
            return store_evaluation(
                self.db, self.actor, self.sample_id, str(self.target), path, result, files
            )
