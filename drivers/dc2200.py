"""Thorlabs DC2200 LED controller (405 nm post-cure lamp), SCPI over USBTMC.

USB VID:PID 0x1313:0x80C8, resource ``USB0::0x1313::0x80C8::<serial>::INSTR``. Headers are
those of Thorlabs' own example and the DC2200 manual §4.3.2 (research/hardware.md §4.1),
verbatim where the instrument is known to be picky: the constant-current header is
``SOURCE1:CCURENT:CURRENT`` (Thorlabs' spelling; ``CCURRENT`` is not accepted), measured
current ``SENSE3:CURRENT:DATA?``, output ``OUTPUT1:STATE ON|OFF``.

:meth:`ThorlabsDC2200.safe_state` switches the output off and proves it by reading the state
back; it is called on open, on exit and by the protocol engine on abort. Every refused
command surfaces as a :class:`~pmt_lab.drivers.errors.LampError` carrying the SCPI error
number. Currents in A, brightness in %.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

from pmt_lab.drivers.errors import LampError
from pmt_lab.drivers.line import LineDevice
from pmt_lab.drivers.scpi import Identity, ScpiDevice
from pmt_lab.drivers.transport import NEWLINE, Transport

logger = logging.getLogger(__name__)

USB_VID = 0x1313
USB_PID = 0x80C8

Mode = Literal["CC", "CB"]


@dataclass(frozen=True)
class LampStatus:
    """A snapshot of the controller.

    Attributes
    ----------
    output_on
        LED output enabled.
    mode
        ``CC`` (constant current) or ``CB`` (constant brightness), as reported.
    current_setpoint
        Constant-current setpoint in A.
    measured_current
        LED current the controller measures, in A.
    current_limit
        The controller's configured limit in A.
    interlock_tripped, head_over_temperature
        Protection flags; either switches the output off.
    """

    output_on: bool
    mode: str
    current_setpoint: float
    measured_current: float
    current_limit: float
    interlock_tripped: bool
    head_over_temperature: bool


class ThorlabsDC2200(LineDevice):
    """The DC2200 as an async driver.

    Parameters
    ----------
    transport
        Usually :class:`~pmt_lab.drivers.transport.VisaTransport`.
    name
        Device label for logs and errors.
    timeout
        Read timeout in s.
    max_current
        Station limit in A on top of the controller's own (the LED's rating).
    """

    error_type = LampError

    def __init__(
        self,
        transport: Transport,
        *,
        name: str = "lamp",
        timeout: float = 2.0,
        max_current: float = 1.0,
    ) -> None:
        super().__init__(transport, NEWLINE, name, timeout)
        self.scpi = ScpiDevice(self.channel, LampError, name)
        self.max_current = max_current
        self.identity: Identity | None = None

    async def open(self) -> None:
        """Connect, check that this is a DC2200, clear the error queue and switch off."""
        await self.open_channel()
        identity = await self.scpi.identify()
        if "DC2200" not in identity.model:
            raise LampError(f"{identity.model!r} is not a DC2200", "WRONG_DEVICE", self.name)
        self.identity = identity
        await self.scpi.write("*CLS")
        await self.safe_state()
        logger.info(
            "[%s] %s S/N %s ready, output off", self.name, identity.model, identity.serial_number
        )

    async def is_on(self) -> bool:
        """Read the output state back from the controller."""
        return await self.scpi.query_bool("OUTPUT1:STATE?")

    async def set_output(self, on: bool) -> None:
        """Switch the LED on or off and verify by read-back (idempotent).

        Raises
        ------
        LampError
            Code ``READBACK`` when the controller reports another state (a tripped
            protection switches it off), or the SCPI error number of a refused command.
        """
        await self.scpi.write(f"OUTPUT1:STATE {'ON' if on else 'OFF'}")
        state = await self.is_on()
        if state != on:
            raise LampError(
                f"output should be {'on' if on else 'off'} but reads {'on' if state else 'off'}"
                " (interlock or over-temperature?)",
                "READBACK",
                self.name,
            )

    async def safe_state(self) -> None:
        """Output off, verified by reading it back; tries three times.

        Raises
        ------
        LampError
            Code ``SAFE_STATE`` when the output could not be confirmed off — the operator
            must switch the lamp off by hand.
        """
        last: LampError | None = None
        for _ in range(3):
            try:
                await self.set_output(False)
                return
            except LampError as exc:
                last = exc
                logger.error("[%s] safe state not confirmed: %s", self.name, exc)
        raise LampError(
            f"could not confirm the LED is off ({last.detail if last else '?'}); switch the "
            "controller off at its front panel",
            "SAFE_STATE",
            self.name,
        )

    async def set_current(self, current: float) -> None:
        """Constant-current mode at ``current`` A (0 < current ≤ station and controller
        limits), verified by read-back of the setpoint."""
        limit = min(self.max_current, await self.current_limit())
        if not 0.0 < current <= limit:
            raise LampError(
                f"current = {current!r} A: allowed above 0 and at most {limit:g} A",
                "RANGE",
                self.name,
            )
        await self.scpi.write("SOURCE1:MODE CC")
        await self.scpi.write(f"SOURCE1:CCURENT:CURRENT {current:.4f}")
        back = await self.scpi.query_float("SOURCE1:CCURENT:CURRENT?")
        if abs(back - current) > 1e-4 + 1e-3 * current:
            raise LampError(f"setpoint reads {back} A, sent {current} A", "READBACK", self.name)

    async def set_brightness(self, percent: float) -> None:
        """Constant-brightness mode at ``percent`` % of the current limit (0 < p ≤ 100)."""
        if not 0.0 < percent <= 100.0:
            raise LampError(
                f"brightness = {percent!r} %: allowed above 0 and at most 100", "RANGE", self.name
            )
        await self.scpi.write("SOURCE1:MODE CB")
        await self.scpi.write(f"SOURCE1:CBRIGHTNESS:BRIGHTNESS {percent:.2f}")

    async def current_limit(self) -> float:
        """The controller's current limit in A."""
        return await self.scpi.query_float("SOURCE1:CURRENT:LIMIT?")

    async def measured_current(self) -> float:
        """The LED current in A as measured by the controller."""
        return await self.scpi.query_float("SENSE3:CURRENT:DATA?")

    async def status(self) -> LampStatus:
        """Read output state, mode, setpoint, measured current, limit and protections."""
        return LampStatus(
            output_on=await self.is_on(),
            mode=(await self.scpi.query("SOURCE1:MODE?")).strip(),
            current_setpoint=await self.scpi.query_float("SOURCE1:CCURENT:CURRENT?"),
            measured_current=await self.measured_current(),
            current_limit=await self.current_limit(),
            interlock_tripped=await self.scpi.query_bool("OUTPUT1:PROTECTION:INTLOCK:TRIPPED?"),
            head_over_temperature=await self.scpi.query_bool(
                "OUTPUT1:PROTECTION:TEMPERATURE:HEAD:TRIPPED?"
            ),
        )

    async def errors(self) -> list[tuple[int, str]]:
        """Drain and return the SCPI error queue."""
        return await self.scpi.errors()
