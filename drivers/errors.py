"""Typed device errors: one exception type per device, each carrying the device's own code.

Transports raise :class:`TransportError` subclasses (timeout, disconnected); a driver turns
them into its own device error with the codes :data:`TIMEOUT`, :data:`DISCONNECTED` or
:data:`GARBLED`, so a caller handles one type per device and can still tell a lost cable from
an overloaded pan. Device codes are the device's own strings (``ES``, ``S +``, SCPI
``-222``…). All of these are :class:`~pmt_lab.errors.PmtLabError`, exit code 1.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from pmt_lab.errors import PmtLabError

TIMEOUT = "TIMEOUT"
"""Code of a device error caused by a reply that did not come within the read timeout."""

DISCONNECTED = "DISCONNECTED"
"""Code of a device error caused by a lost port, socket or USB device."""

GARBLED = "GARBLED"
"""Code of a device error caused by a reply the driver cannot parse."""


class DeviceError(PmtLabError):
    """An instrument failed, refused or could not be reached.

    Parameters
    ----------
    message
        What happened, in the lab's words.
    code
        The device's own error code, or one of :data:`TIMEOUT`, :data:`DISCONNECTED`,
        :data:`GARBLED`.
    device
        The device's name as shown to the operator (e.g. ``balance``).
    """

    device_kind = "device"

    def __init__(self, message: str, code: str | None = None, device: str | None = None) -> None:
        self.code = code
        self.device = device or self.device_kind
        prefix = f"{self.device}: " if not message.startswith(f"{self.device}:") else ""
        suffix = f" [{code}]" if code else ""
        super().__init__(f"{prefix}{message}{suffix}")
        self.detail = message

    @property
    def is_timeout(self) -> bool:
        """True when the device did not answer within its timeout."""
        return self.code == TIMEOUT

    @property
    def is_disconnected(self) -> bool:
        """True when the connection to the device is lost."""
        return self.code == DISCONNECTED


class TransportError(DeviceError):
    """The byte channel failed (raised by transports; drivers re-raise as their own type)."""

    device_kind = "transport"


class TransportTimeoutError(TransportError):
    """No complete message arrived within the read timeout."""

    def __init__(self, message: str, device: str | None = None) -> None:
        super().__init__(message, TIMEOUT, device)


class TransportDisconnectedError(TransportError):
    """The port, socket or USB device is gone (or was never opened)."""

    def __init__(self, message: str, device: str | None = None) -> None:
        super().__init__(message, DISCONNECTED, device)


class BalanceError(DeviceError):
    """The balance refused a command or reported a fault (MT-SICS codes such as ``S +``)."""

    device_kind = "balance"


class LampError(DeviceError):
    """The LED controller refused a command or reported an error (SCPI error number)."""

    device_kind = "lamp"


class RadiometerError(DeviceError):
    """The power meter refused a command or reported an error (SCPI error number)."""

    device_kind = "radiometer"


class CaliperError(DeviceError):
    """The caliper readout gave no value or an error status."""

    device_kind = "caliper"


class PrinterError(DeviceError):
    """The printer job could not be written, delivered or exposed."""

    device_kind = "printer"


class PrinterFileError(PrinterError):
    """A printer file is malformed; ``code`` names the part (e.g. ``LAYERDEF``, ``PW0``)."""


def wrap_transport_error(
    exc: TransportError, error_type: type[DeviceError], device: str
) -> DeviceError:
    """Return ``exc`` re-expressed as ``error_type`` with the same code (for ``raise … from``)."""
    return error_type(exc.detail, exc.code, device)


@contextmanager
def translated(
    error_type: type[DeviceError],
    device: str,
    on_reply_error: Callable[[DeviceError], None] | None = None,
) -> Iterator[None]:
    """Re-raise what fails inside the block as ``error_type`` named ``device``.

    A :class:`TransportError` becomes ``error_type`` with the same code (chained ``from`` the
    transport's error). An ``error_type`` raised by a reply parser (which knows no device
    name) is re-raised with ``device`` as its name, after ``on_reply_error`` has seen it (a
    driver marks its channel stale there). Any other exception passes unchanged.

    Parameters
    ----------
    error_type
        The device's exception type.
    device
        The device's name as shown to the operator.
    on_reply_error
        Called with a parser's error before it is re-raised.
    """
    try:
        yield
    except TransportError as exc:
        raise wrap_transport_error(exc, error_type, device) from exc
    except DeviceError as exc:
        if not isinstance(exc, error_type):
            raise
        if on_reply_error is not None:
            on_reply_error(exc)
        if exc.device == device:
            raise
        raise error_type(exc.detail, exc.code, device) from None
