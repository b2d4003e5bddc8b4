"""The post-cure lamp (Thorlabs DC2200) and the radiometer (Thorlabs PM100) as simulators
sharing one optical model.

:class:`Dc2200Simulator` answers the headers :mod:`pmt_lab.drivers.dc2200` sends; its LED
warms up and droops after switch-on and ages with on-time (:class:`~pmt_lab.simulators.
physics.LedModel`). :class:`Pm100Simulator` reads the irradiance that lamp produces at the
film, times the sensor area, with seeded noise and the responsivity error of a wrongly set
correction wavelength. ``OVERLOAD`` trips the head over-temperature protection, which
switches the output off as the real controller does.
"""

from __future__ import annotations

import logging

import numpy as np

from pmt_lab.clock import Clock
from pmt_lab.simulators.faults import Fault, FaultPlan
from pmt_lab.simulators.physics import LedModel
from pmt_lab.simulators.scpi import ScpiSimulator, parse_number, parse_switch

logger = logging.getLogger(__name__)


class Dc2200Simulator(ScpiSimulator):
    """A simulated DC2200 driving a 405 nm LED.

    Parameters
    ----------
    clock
        Simulator time (warm-up and aging run on it).
    led
        Optical model of the LED at the film.
    current_limit
        The controller's current limit in A.
    seed, faults
        Noise seed and fault plan.
    """

    def __init__(
        self,
        clock: Clock,
        *,
        led: LedModel | None = None,
        current_limit: float = 1.0,
        seed: int = 0,
        faults: FaultPlan | None = None,
        serial_number: str = "M00000001",
    ) -> None:
        super().__init__(seed=seed, faults=faults)
        self.clock = clock
        self.led = led or LedModel()
        self.current_limit = current_limit
        self.serial_number = serial_number
        self.mode = "CC"
        self.cc_current = 0.1
        self.brightness = 10.0
        self.output_on = False
        self._on_since = 0.0
        self.on_seconds = 0.0
        """Accumulated on-time in s (drives aging)."""
        self.head_over_temperature = False
        self.interlock = False
        self.output_log: list[tuple[float, bool]] = []
        """Every change of the output: (clock time in s, on)."""
        # Slow ambient drift: three seeded sinusoids with 7–41 min periods.
        self._drift_periods = np.array([420.0, 1130.0, 2460.0])
        self._drift_phases = self.rng.uniform(0.0, 2.0 * np.pi, 3)
        reg = self.command
        reg("*IDN", True, self._idn)
        reg("*RST", False, self._rst)
        reg("SOURce1:MODE", False, self._set_mode)
        reg("SOURce1:MODE", True, self._get_mode)
        reg("SOURce1:CCURent:CURRent", False, self._set_current)
        reg("SOURce1:CCURent:CURRent", True, self._get_current)
        reg("SOURce1:CBRightness:BRIGhtness", False, self._set_brightness)
        reg("SOURce1:CBRightness:BRIGhtness", True, self._get_brightness)
        reg("SOURce1:CURRent:LIMit", True, self._get_limit)
        reg("OUTPut1:STATe", False, self._set_output)
        reg("OUTPut1:STATe", True, self._get_output)
        reg("SENSe3:CURRent:DATA", True, self._measured)
        reg("OUTPut1:PROTection:INTLock:TRIPped", True, self._interlock)
        reg("OUTPut1:PROTection:TEMPerature:HEAD:TRIPped", True, self._head_temp)

    # ------------------------------------------------------------------ physics

    def drive_current(self) -> float:
        """The LED current now in A (0 when off)."""
        self._check_protection()
        if not self.output_on:
            return 0.0
        if self.mode == "CB":
            return self.current_limit * self.brightness / 100.0
        return self.cc_current

    def _check_protection(self) -> None:
        if self.faults.is_active(Fault.OVERLOAD) and self.output_on:
            self.head_over_temperature = True
            self._switch(False)

    def irradiance(self) -> float:
        """Mean irradiance at the film in mW/cm² now: warm-up droop and aging, no drift or
        flicker."""
        current = self.drive_current()
        if current <= 0:
            return 0.0
        on_for = self.clock.monotonic() - self._on_since
        hours = (self.on_seconds + on_for) / 3600.0
        return self.led.irradiance(current, on_for, hours)

    def drift(self) -> float:
        """Relative slow drift now (ambient temperature), within ±``led.drift``."""
        t = self.clock.monotonic()
        waves = np.sin(2.0 * np.pi * t / self._drift_periods + self._drift_phases)
        return float(self.led.drift * waves.mean())

    def irradiance_sample(self) -> float:
        """Instantaneous irradiance in mW/cm²: mean × (1 + drift) with flicker (seeded)."""
        mean = self.irradiance()
        if mean == 0.0:
            return 0.0
        flicker = float(self.rng.normal(0.0, self.led.noise))
        return mean * (1.0 + self.drift() + flicker)

    def _switch(self, on: bool) -> None:
        now = self.clock.monotonic()
        if on and not self.output_on:
            self._on_since = now
        if not on and self.output_on:
            self.on_seconds += now - self._on_since
        if on != self.output_on:
            self.output_log.append((now, on))
            logger.info("[lamp-sim] output %s at t = %.3f s", "ON" if on else "OFF", now)
        self.output_on = on

    # ------------------------------------------------------------------ SCPI

    async def _idn(self, args: list[str]) -> str:
        return f"Thorlabs,DC2200,{self.serial_number},1.0.4"

    async def _rst(self, args: list[str]) -> None:
        self._switch(False)
        self.mode, self.cc_current, self.brightness = "CC", 0.1, 10.0

    async def _set_mode(self, args: list[str]) -> None:
        if len(args) != 1 or args[0].upper() not in ("CC", "CB"):
            raise ValueError("mode CC or CB")
        self.mode = args[0].upper()

    async def _get_mode(self, args: list[str]) -> str:
        return self.mode

    async def _set_current(self, args: list[str]) -> None:
        self.cc_current = parse_number(args, 0.0, self.current_limit)

    async def _get_current(self, args: list[str]) -> str:
        return f"{self.cc_current:.6E}"

    async def _set_brightness(self, args: list[str]) -> None:
        self.brightness = parse_number(args, 0.0, 100.0)

    async def _get_brightness(self, args: list[str]) -> str:
        return f"{self.brightness:.6E}"

    async def _get_limit(self, args: list[str]) -> str:
        return f"{self.current_limit:.6E}"

    async def _set_output(self, args: list[str]) -> None:
        on = parse_switch(args)
        self._check_protection()
        if on and (self.head_over_temperature or self.interlock):
            self.push_error(-300, "Device-specific error;protection tripped")
            return
        self._switch(on)

    async def _get_output(self, args: list[str]) -> str:
        self._check_protection()
        return "1" if self.output_on else "0"

    async def _measured(self, args: list[str]) -> str:
        current = self.drive_current()
        noisy = current * (1 + float(self.rng.normal(0, 1e-4))) if current else 0.0
        return f"{noisy:.6E}"

    async def _interlock(self, args: list[str]) -> str:
        return "1" if self.interlock else "0"

    async def _head_temp(self, args: list[str]) -> str:
        self._check_protection()
        return "1" if self.head_over_temperature else "0"


def silicon_responsivity(wavelength: float) -> float:
    """Relative responsivity of a Si photodiode in A/W, linear in wavelength between 350 and
    950 nm (constant quantum efficiency; a first-order model)."""
    return max(0.0, min(wavelength, 950.0) - 300.0) / 650.0


class Pm100Simulator(ScpiSimulator):
    """A simulated PM100USB with an S120VC head looking at a :class:`Dc2200Simulator`.

    Parameters
    ----------
    lamp
        The simulated lamp whose irradiance the sensor sees.
    sensor_area
        Sensor aperture in cm².
    true_wavelength
        Wavelength of the light in nm.
    noise
        Relative standard deviation of a reading.
    """

    def __init__(
        self,
        lamp: Dc2200Simulator,
        *,
        sensor_area: float = 0.709,
        true_wavelength: float = 405.0,
        noise: float = 0.003,
        seed: int = 0,
        faults: FaultPlan | None = None,
    ) -> None:
        super().__init__(seed=seed, faults=faults)
        self.lamp = lamp
        self.sensor_area = sensor_area
        self.true_wavelength = true_wavelength
        self.noise = noise
        self.wavelength = 633.0
        self.unit = "W"
        self.auto_range = False
        reg = self.command
        reg("*IDN", True, self._idn)
        reg("SYSTem:SENSor:IDN", True, self._sensor)
        reg("SENSe:CORRection:WAVelength", False, self._set_wavelength)
        reg("SENSe:CORRection:WAVelength", True, self._get_wavelength)
        reg("SENSe:POWer:UNIT", False, self._set_unit)
        reg("SENSe:POWer:RANGe:AUTO", False, self._set_auto)
        reg("SENSe:POWer:RANGe:AUTO", True, self._get_auto)
        reg("MEASure:POWer", True, self._measure)

    async def _idn(self, args: list[str]) -> str:
        return "Thorlabs,PM100USB,P2000001,1.7.0"

    async def _sensor(self, args: list[str]) -> str:
        return "S120VC,SIM000001,01-Jan-2026,1,18,289"

    async def _set_wavelength(self, args: list[str]) -> None:
        self.wavelength = parse_number(args, 200.0, 1100.0)

    async def _get_wavelength(self, args: list[str]) -> str:
        return f"{self.wavelength:.6E}"

    async def _set_unit(self, args: list[str]) -> None:
        if len(args) != 1 or args[0].upper() not in ("W", "DBM"):
            raise ValueError("unit W or DBM")
        self.unit = args[0].upper()

    async def _set_auto(self, args: list[str]) -> None:
        self.auto_range = parse_switch(args)

    async def _get_auto(self, args: list[str]) -> str:
        return "1" if self.auto_range else "0"

    def true_power(self) -> float:
        """Power on the aperture in W now (mW/cm² × cm² / 1000), drift and flicker included."""
        return self.lamp.irradiance_sample() * self.sensor_area / 1000.0

    async def _measure(self, args: list[str]) -> str:
        watts = self.true_power()
        correction = silicon_responsivity(self.true_wavelength) / max(
            silicon_responsivity(self.wavelength), 1e-6
        )
        reading = watts * correction * (1 + float(self.rng.normal(0, self.noise)))
        reading += float(self.rng.normal(0, 2e-9))  # dark noise
        return f"{reading:.6E}"
