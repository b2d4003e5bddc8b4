"""Build real drivers from the station config (the simulated ones are the composition root's
business: ``url = "sim"`` is refused here, since drivers never import simulators).

URL forms: a serial device (``/dev/ttyUSB0``, ``COM3``), any pyserial URL
(``socket://HOST:PORT``, ``rfc2217://…``, ``loop://``), or a VISA resource
(``USB0::0x1313::0x80C8::M00123456::INSTR``, ``TCPIP::HOST::PORT::SOCKET``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pmt_lab.drivers.caliper import MitutoyoCaliper, UsbItnTransport
from pmt_lab.drivers.dc2200 import ThorlabsDC2200
from pmt_lab.drivers.mt_sics import MettlerToledoBalance
from pmt_lab.drivers.pm100 import ThorlabsPM100
from pmt_lab.drivers.transport import SerialTransport, Transport, VisaTransport
from pmt_lab.errors import BadInputError

if TYPE_CHECKING:
    from pmt_lab.config import (
        BalanceSection,
        CaliperSection,
        DeviceSection,
        LampSection,
        RadiometerSection,
    )

VISA_PREFIXES = ("USB", "TCPIP", "GPIB", "ASRL", "VXI")


def is_visa_resource(url: str) -> bool:
    """True for VISA resource strings (``USB0::…::INSTR``)."""
    return "::" in url and url.upper().startswith(VISA_PREFIXES)


def _real(section: DeviceSection, what: str) -> str:
    if section.url in ("sim", "manual", ""):
        raise BadInputError(f"{what}.url = {section.url!r} is not a real instrument")
    return section.url


def transport_for(url: str, name: str, **serial: object) -> Transport:
    """A VISA transport for VISA resources, else a pyserial one (``serial`` line settings)."""
    if is_visa_resource(url):
        return VisaTransport(url, name)
    return SerialTransport(url, name, **serial)  # type: ignore[arg-type]


def balance_from_config(section: BalanceSection) -> MettlerToledoBalance:
    """The MT-SICS balance at ``balance.url`` with its line settings."""
    transport = transport_for(
        _real(section, "balance"),
        "balance",
        baudrate=section.baudrate,
        bytesize=section.bytesize,
        parity=section.parity,
        stopbits=section.stopbits,
    )
    return MettlerToledoBalance(
        transport, timeout=section.timeout, stable_timeout=section.stable_timeout
    )


def lamp_from_config(section: LampSection) -> ThorlabsDC2200:
    """The DC2200 at ``lamp.url`` (a VISA resource)."""
    transport = transport_for(_real(section, "lamp"), "lamp")
    return ThorlabsDC2200(transport, timeout=section.timeout, max_current=section.max_current)


def radiometer_from_config(section: RadiometerSection) -> ThorlabsPM100:
    """The PM100 at ``radiometer.url`` (a VISA resource)."""
    transport = transport_for(_real(section, "radiometer"), "radiometer")
    return ThorlabsPM100(
        transport,
        sensor_area=section.sensor_area,
        wavelength=section.wavelength,
        timeout=section.timeout,
    )


def caliper_from_config(section: CaliperSection) -> MitutoyoCaliper:
    """The caliper readout at ``caliper.url``: ``usb-itn`` for the raw USB cable, else the
    virtual COM port."""
    url = _real(section, "caliper")
    transport: Transport = UsbItnTransport() if url == "usb-itn" else transport_for(url, "caliper")
    return MitutoyoCaliper(transport, timeout=section.timeout)
