"""Caliper readout: Mitutoyo USB-ITN style, with manual entry as the always-available fallback.

Wire facts (research/hardware.md §5, from public USB-ITN code): request ``1\\r``, reply
``01A+00012.34\\r`` — a two-digit channel ID, a status letter (``A`` = valid reading) and the
signed value in mm. Over the virtual-COM driver the bytes go through a serial transport;
without it, :class:`UsbItnTransport` sends the same request as USB vendor requests
(VID 0x0FE7, PID 0x4001: init ``bRequest 0x01, wValue 0xA5A5``, then ``0x02``; per reading
``bRequest 0x03`` with ``1\\r`` and a read of the IN endpoint). Lengths in mm.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pmt_lab.drivers.errors import (
    GARBLED,
    CaliperError,
    DeviceError,
    TransportDisconnectedError,
    TransportTimeoutError,
)
from pmt_lab.drivers.line import LineDevice
from pmt_lab.drivers.transport import CR, Transport, WorkerTransport

logger = logging.getLogger(__name__)

USB_VID = 0x0FE7
USB_PID = 0x4001
MAX_LENGTH = 2000.0
"""Largest plausible reading in mm."""

_REPLY = re.compile(r"^(\d{2})([A-Z])([+-]\d{1,7}(?:\.\d{1,5})?)?$")


@dataclass(frozen=True)
class CaliperReading:
    """One length.

    Attributes
    ----------
    value
        Length in mm.
    source
        ``caliper`` (read from the instrument) or ``manual`` (typed by the operator).
    raw
        The reply or the typed text.
    """

    value: float
    source: str
    raw: str


def parse_reading(reply: str) -> float:
    """Parse ``01A+00012.34`` into mm.

    Raises
    ------
    CaliperError
        ``STATUS <letter>`` for a status other than ``A``, ``GARBLED`` for anything else.
    """
    match = _REPLY.match(reply.strip())
    if match is None:
        raise CaliperError(f"garbled reply {reply[:40]!r}", GARBLED)
    status, number = match.group(2), match.group(3)
    if status != "A":
        raise CaliperError(f"caliper status {status!r} (no valid reading)", f"STATUS {status}")
    if number is None:
        raise CaliperError(f"reply {reply!r} has no value", GARBLED)
    value = float(number)
    if not math.isfinite(value) or abs(value) > MAX_LENGTH:
        raise CaliperError(f"implausible reading {value} mm", GARBLED)
    return value


class Caliper(Protocol):
    """Anything that yields a length in mm."""

    async def measure(self, prompt: str) -> CaliperReading:
        """Return one length; ``prompt`` tells the operator what to measure."""
        ...


class MitutoyoCaliper(LineDevice):
    """A USB-ITN (or compatible) caliper readout.

    Parameters
    ----------
    transport
        Serial transport on the virtual COM port, or :class:`UsbItnTransport`.
    name, timeout
        Device label; read timeout in s.
    """

    error_type = CaliperError

    def __init__(self, transport: Transport, *, name: str = "caliper", timeout: float = 2.0):
        super().__init__(transport, CR, name, timeout)

    async def open(self) -> None:
        """Open the transport."""
        await self.open_channel()

    async def safe_state(self) -> None:
        """Nothing to switch off."""

    async def read(self) -> float:
        """Request one reading; return mm."""
        with self.translated():
            reply = await self.channel.query("1")
        with self.translated(self._stale):
            return parse_reading(reply)

    def _stale(self, _: DeviceError) -> None:
        self.channel.mark_stale()

    async def measure(self, prompt: str) -> CaliperReading:
        """Read the caliper (the operator holds it on the part and presses DATA)."""
        reply_value = await self.read()
        return CaliperReading(reply_value, "caliper", f"{reply_value:.2f}")


Entry = Callable[[str], Awaitable[str]]
"""Ask the operator for text (TUI dialog, CLI prompt, scripted operator)."""


class ManualCaliper:
    """Manual entry: the operator types the length in mm.

    Parameters
    ----------
    entry
        Asks the operator and returns the typed text.
    maximum
        Largest accepted length in mm.
    attempts
        How many times to ask before giving up.
    """

    def __init__(self, entry: Entry, *, maximum: float = 300.0, attempts: int = 3) -> None:
        self.entry = entry
        self.maximum = maximum
        self.attempts = attempts

    async def measure(self, prompt: str) -> CaliperReading:
        """Ask until a number in (0, maximum] mm is typed.

        Raises
        ------
        CaliperError
            Code ``ENTRY`` after ``attempts`` invalid answers.
        """
        message = f"{prompt} (mm)"
        for _ in range(self.attempts):
            text = (await self.entry(message)).strip().replace(",", ".")
            try:
                value = float(text)
            except ValueError:
                message = f"{text!r} is not a number. {prompt} (mm)"
                continue
            if math.isfinite(value) and 0.0 < value <= self.maximum:
                return CaliperReading(value, "manual", text)
            message = f"{text} mm is outside 0–{self.maximum:g} mm. {prompt} (mm)"
        raise CaliperError(f"no valid length after {self.attempts} attempts", "ENTRY")


class UsbItnTransport(WorkerTransport):
    """The USB-ITN cable spoken to directly with pyusb vendor requests.

    Parameters
    ----------
    find
        Device finder (``usb.core.find``); injectable for tests.
    """

    def __init__(self, name: str = "caliper", find: Callable[..., Any] | None = None) -> None:
        super().__init__(name)
        self._find = find
        self._device: Any = None
        self._endpoint: Any = None
        self.target = "USB-ITN cable"

    @property
    def is_open(self) -> bool:
        """True while the cable is claimed."""
        return self._device is not None

    def _open_blocking(self) -> None:
        find = self._find
        if find is None:
            import usb.core

            find = usb.core.find
        device = find(idVendor=USB_VID, idProduct=USB_PID)
        if device is None:
            raise TransportDisconnectedError("no USB-ITN cable (0FE7:4001) found", self.name)
        try:
            if device.is_kernel_driver_active(0):
                device.detach_kernel_driver(0)
            device.set_configuration(1)
            device.ctrl_transfer(0x40, 0x01, 0xA5A5, 0, None)
            device.ctrl_transfer(0xC0, 0x02, 0, 0, 1)
            config = device.get_active_configuration()
            interface = config[(0, 0)]
            self._endpoint = next(
                ep for ep in interface if ep.bEndpointAddress & 0x80
            )  # the IN endpoint
        except Exception as exc:
            raise TransportDisconnectedError(f"cannot claim USB-ITN: {exc}", self.name) from None
        self._device = device

    def _close_blocking(self) -> None:
        self._device = None
        self._endpoint = None

    def _write_blocking(self, data: bytes) -> None:
        """Send the request as vendor request 0x03."""
        if self._device is None:
            raise TransportDisconnectedError("USB-ITN not open", self.name)
        try:
            self._device.ctrl_transfer(0x40, 0x03, 0, 0, data)
        except Exception as exc:
            self._device = None
            raise TransportDisconnectedError(f"lost USB-ITN: {exc}", self.name) from None

    def _read_chunk_blocking(self, remaining: float, terminator: bytes) -> bytes:
        """One reply packet from the IN endpoint; the reply always ends in CR, so a packet
        without one counts as the whole message."""
        if self._device is None or self._endpoint is None:
            raise TransportDisconnectedError("USB-ITN not open", self.name)
        try:
            chunk = bytes(self._endpoint.read(64, timeout=max(1, int(remaining * 1000))))
        except Exception as exc:
            if "timeout" in str(exc).lower():
                raise TransportTimeoutError(f"no reply within {remaining:g} s", self.name) from None
            self._device = None
            raise TransportDisconnectedError(f"lost USB-ITN: {exc}", self.name) from None
        return chunk if terminator in chunk else chunk + terminator
