"""Printer jobs: a design bitmap → the profile's native file → a USB stick → an
operator-confirmed exposure with its record.

:func:`build_job` applies the profile's orientation and writes the native file (or ``.sl1``);
:class:`ExposureFlow` is the printer "driver" for a machine without a remote channel: the
operator confirms the start on the touchscreen, the station times the exposure on its clock
and asks the operator to confirm the end, and the result carries start and end times, the
file hash, the exposure time and the pitch for the record.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from numpy.typing import ArrayLike

from pmt_lab.clock import Clock
from pmt_lab.drivers.errors import PrinterError
from pmt_lab.drivers.printer.anycubic import PhotonLayer, stored_lit_pixels, write_photon
from pmt_lab.drivers.printer.delivery import DeliveryReceipt, deliver, sha256_hex
from pmt_lab.drivers.printer.sl1 import write_sl1
from pmt_lab.errors import BadInputError
from pmt_lab.printers import PrinterProfile

logger = logging.getLogger(__name__)


def check_exposure(profile: PrinterProfile, exposure_time: float) -> None:
    """Check a one-layer job's exposure (s) against ``profile``'s limits.

    The only layer is a bottom layer and its exposure is also the HEADER's normal
    exposure, so both limits apply (for the shipped profiles: 1–120 s).

    Raises
    ------
    BadInputError
        Outside the limits; the message names the profile, the limits and their source.
    """
    limits = profile.exposure_limits
    low = max(limits.min_exposure, limits.min_bottom_exposure)
    high = min(limits.max_exposure, limits.max_bottom_exposure)
    ok = isinstance(exposure_time, int | float) and not isinstance(exposure_time, bool)
    if not ok or not low <= exposure_time <= high:
        raise BadInputError(
            f"exposure = {exposure_time!r} s is outside {low:g}–{high:g} s, what "
            f"{profile.key} accepts for a one-layer job (its exposure is both the bottom "
            f"and the normal exposure; limits from {limits.source})"
        )


@dataclass(frozen=True)
class PrinterJob:
    """A job file ready to deliver.

    Attributes
    ----------
    filename
        Suggested file name with the profile's extension.
    data
        File bytes.
    sha256
        Hex digest of ``data``.
    exposure_time
        s.
    lit_pixels
        Exposed pixels of the (single) layer.
    profile
        Profile it was built for.
    """

    filename: str
    data: bytes
    sha256: str
    exposure_time: float
    lit_pixels: int
    profile: PrinterProfile


def build_job(
    profile: PrinterProfile,
    design: ArrayLike,
    exposure_time: float,
    name: str = "pmt",
    *,
    file_format: str | None = None,
) -> PrinterJob:
    """Turn one design bitmap into a one-layer job file.

    Parameters
    ----------
    profile
        Target printer.
    design : (resolution_y, resolution_x) bool or uint8
        Bitmap as seen from above the LCD (white / True = expose).
    exposure_time
        Exposure in s, within the profile's limits (:func:`check_exposure`).
    name
        File stem (letters, digits, ``-``, ``_``).
    file_format
        ``sl1`` for the interchange format; default the profile's native format.
    """
    check_exposure(profile, exposure_time)
    if not name or not all(c.isalnum() or c in "-_" for c in name):
        raise BadInputError(f"job name {name!r}: letters, digits, '-' and '_' only")
    grid = profile.to_file_grid(design)
    fmt = file_format or profile.file_format
    if fmt == "sl1":
        data = write_sl1(profile, [grid], exposure_time=exposure_time, job_dir=name)
    else:
        data = write_photon(profile, [PhotonLayer(grid, exposure_time)])
    return PrinterJob(
        filename=f"{name}.{fmt}",
        data=data,
        sha256=sha256_hex(data),
        exposure_time=exposure_time,
        lit_pixels=stored_lit_pixels(grid),
        profile=profile,
    )


Confirm = Callable[[str], Awaitable[bool]]
"""Ask the operator a yes/no question; ``True`` = confirmed."""


@dataclass(frozen=True)
class ExposureRecord:
    """What an exposure did, for the database.

    Attributes
    ----------
    started_at, ended_at
        UTC times of the operator's start and end confirmations.
    planned_exposure
        Exposure time in the job, s.
    measured_exposure
        Station clock time between the confirmations, s.
    file_sha256, filename
        The delivered job.
    pixel_pitch_x, pixel_pitch_y
        mm.
    printer
        Profile key.
    """

    started_at: datetime
    ended_at: datetime
    planned_exposure: float
    measured_exposure: float
    file_sha256: str
    filename: str
    pixel_pitch_x: float
    pixel_pitch_y: float
    printer: str


class ExposureFlow:
    """Deliver a job and run an operator-confirmed exposure on the station's clock.

    Parameters
    ----------
    clock
        The station clock (virtual in dry runs).
    confirm
        Operator dialog: returns True when the operator confirms.
    usb_folder
        Mounted stick or gadget folder.
    """

    def __init__(self, clock: Clock, confirm: Confirm, usb_folder: Path | str) -> None:
        self.clock = clock
        self.confirm = confirm
        self.usb_folder = Path(usb_folder)
        self.receipt: DeliveryReceipt | None = None

    def deliver(self, job: PrinterJob) -> DeliveryReceipt:
        """Write the job to the stick atomically and verify it."""
        self.receipt = deliver(job.data, self.usb_folder, job.filename)
        return self.receipt

    async def expose(self, job: PrinterJob) -> ExposureRecord:
        """Ask for the start, time the exposure, ask for the end; return the record.

        Raises
        ------
        PrinterError
            Code ``NOT_STARTED`` when the operator declines the start, ``NOT_CONFIRMED`` when
            the end is not confirmed, ``NOT_DELIVERED`` when :meth:`deliver` was not run.
        """
        if self.receipt is None or self.receipt.sha256 != job.sha256:
            raise PrinterError("deliver the job before exposing it", "NOT_DELIVERED")
        started = await self.confirm(
            f"Insert the stick, select {job.filename} and press Print on the "
            f"{job.profile.machine_name}. Exposure {job.exposure_time:g} s. Confirm when the "
            "LCD lights up."
        )
        if not started:
            raise PrinterError("the operator did not start the exposure", "NOT_STARTED")
        started_at, t0 = self.clock.now(), self.clock.monotonic()
        logger.info("[printer] exposure of %s started", job.filename)
        await self.clock.sleep(job.exposure_time)
        ended = await self.confirm(
            f"{job.exposure_time:g} s have passed. Confirm when the printer's LCD is dark."
        )
        ended_at, t1 = self.clock.now(), self.clock.monotonic()
        if not ended:
            raise PrinterError("the operator did not confirm the end of exposure", "NOT_CONFIRMED")
        return ExposureRecord(
            started_at=started_at,
            ended_at=ended_at,
            planned_exposure=job.exposure_time,
            measured_exposure=t1 - t0,
            file_sha256=job.sha256,
            filename=job.filename,
            pixel_pitch_x=job.profile.pixel_pitch_x,
            pixel_pitch_y=job.profile.pixel_pitch_y,
            printer=job.profile.key,
        )
