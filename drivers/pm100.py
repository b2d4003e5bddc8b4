"""Thorlabs PM100 family power meters (PM100D/USB, PM101), SCPI over USBTMC.

VID 0x1313 (PIDs 0x8075/0x8076/0x8078 seen in public code): match by VID and ``*IDN?``.
Commands (Thorlabs PMxxx SCPI examples; research/hardware.md §4.5): ``SYST:SENS:IDN?`` (the
attached sensor), ``SENS:CORR:WAV 405`` (responsivity correction for the lamp's wavelength),
``SENS:POW:UNIT W``, ``SENS:POW:RANG:AUTO ON`` and ``MEAS:POW?`` (W). Irradiance at the film
is power over the sensor's aperture area when the aperture is fully and evenly lit (a flood
lamp): mW/cm² = 1000 · W / cm². Dose = irradiance × time (20 mW/cm² × 300 s = 6 J/cm²).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from pmt_lab.drivers.errors import GARBLED, RadiometerError
from pmt_lab.drivers.line import LineDevice
from pmt_lab.drivers.scpi import Identity, ScpiDevice
from pmt_lab.drivers.transport import NEWLINE, Transport
from pmt_lab.errors import BadInputError

logger = logging.getLogger(__name__)

USB_VID = 0x1313
MODELS = ("PM100", "PM101", "PM102", "PM103", "PM16", "PM400")


MAX_SENSOR_AREA = 100.0
"""Largest sensor aperture accepted, cm² (the largest PM-series heads are Ø 50 mm, ~20 cm²)."""
WAVELENGTH_RANGE = (185.0, 25000.0)
"""Correction wavelengths a PM100-family sensor can be set to, nm (UV photodiode to
thermal head)."""


def _check_range(
    field: str, value: object, unit: str, low: float, high: float, *, low_open: bool = False
) -> None:
    """Raise `BadInputError` naming the field, the value and the allowed range."""
    number = value if isinstance(value, int | float) and not isinstance(value, bool) else None
    ok = (
        number is not None
        and math.isfinite(number)
        and (low < number if low_open else low <= number)
        and number <= high
    )
    if not ok:
        bracket = "(" if low_open else "["
        raise BadInputError(
            f"radiometer: {field} = {value!r} {unit}: allowed {bracket}{low:g}, {high:g}] {unit}"
        )


@dataclass(frozen=True)
class IrradianceReading:
    """One reading.

    Attributes
    ----------
    power
        Optical power on the sensor in W.
    irradiance
        mW/cm² over the sensor aperture.
    wavelength
        Correction wavelength in nm the meter used.
    """

    power: float
    irradiance: float
    wavelength: float


class ThorlabsPM100(LineDevice):
    """A PM100-family meter as an async driver.

    Parameters
    ----------
    transport
        Usually :class:`~pmt_lab.drivers.transport.VisaTransport`.
    sensor_area
        Aperture area of the sensor head in cm² (S120VC: Ø 9.5 mm → 0.709 cm²).
    wavelength
        Correction wavelength in nm (the lamp's: 405).
    name, timeout
        Device label; read timeout in s.
    """

    error_type = RadiometerError

    def __init__(
        self,
        transport: Transport,
        *,
        sensor_area: float,
        wavelength: float = 405.0,
        name: str = "radiometer",
        timeout: float = 2.0,
    ) -> None:
        _check_range("sensor_area", sensor_area, "cm²", 0.0, MAX_SENSOR_AREA, low_open=True)
        _check_range("wavelength", wavelength, "nm", *WAVELENGTH_RANGE)
        _check_range("timeout", timeout, "s", 0.0, 600.0, low_open=True)
        super().__init__(transport, NEWLINE, name, timeout)
        self.scpi = ScpiDevice(self.channel, RadiometerError, name)
        self.sensor_area = sensor_area
        self.wavelength = wavelength
        self.identity: Identity | None = None
        self.sensor: str = ""

    async def open(self) -> None:
        """Connect, check the model, set wavelength, unit W and auto range (read back)."""
        await self.open_channel()
        identity = await self.scpi.identify()
        if not identity.model.startswith(MODELS):
            raise RadiometerError(
                f"{identity.model!r} is not a PM100-family meter", "WRONG_DEVICE", self.name
            )
        self.identity = identity
        await self.scpi.write("*CLS")
        self.sensor = (await self.scpi.query("SYST:SENS:IDN?")).split(",")[0].strip()
        await self.scpi.write(f"SENS:CORR:WAV {self.wavelength:g}")
        back = await self.scpi.query_float("SENS:CORR:WAV?")
        if abs(back - self.wavelength) > 0.5:
            raise RadiometerError(
                f"wavelength reads {back:g} nm, set {self.wavelength:g} nm (outside the "
                "sensor's range?)",
                "READBACK",
                self.name,
            )
        await self.scpi.write("SENS:POW:UNIT W")
        await self.scpi.write("SENS:POW:RANG:AUTO ON")
        logger.info(
            "[%s] %s with sensor %s at %g nm",
            self.name,
            identity.model,
            self.sensor,
            self.wavelength,
        )

    async def safe_state(self) -> None:
        """A meter has nothing to switch off; drop pending input."""
        await self.drop_input("meter")

    async def power(self) -> float:
        """Measured power in W (``MEAS:POW?``); negative noise below zero is kept."""
        value = await self.scpi.query_float("MEAS:POW?")
        if value > 10.0:
            raise RadiometerError(f"implausible power {value} W", GARBLED, self.name)
        return value

    async def read(self) -> IrradianceReading:
        """One reading: power in W and irradiance in mW/cm² over the aperture."""
        watts = await self.power()
        return IrradianceReading(watts, 1000.0 * watts / self.sensor_area, self.wavelength)
