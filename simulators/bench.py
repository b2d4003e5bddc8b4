"""A whole simulated bench on one clock: every instrument's simulator, wired in-process to
the station's real drivers.

This is what the composition root builds for ``url = "sim"`` sections and what dry runs
use: the drivers are the production classes, only the transport is an
:class:`~pmt_lab.simulators.server.InProcessTransport`. Seeds, speed and faults come from
each config section (``sim_seed``, ``sim_faults``); the clock is shared, so a virtual clock
makes a 12 h swelling pass in milliseconds while the balance, the lamp's warm-up and the
printer's exposure all see the same time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pmt_lab.clock import Clock
from pmt_lab.config import Settings
from pmt_lab.drivers.caliper import MitutoyoCaliper
from pmt_lab.drivers.dc2200 import ThorlabsDC2200
from pmt_lab.drivers.mt_sics import MettlerToledoBalance
from pmt_lab.drivers.pm100 import ThorlabsPM100
from pmt_lab.printers import get_profile
from pmt_lab.simulators.balance import BalanceSimulator
from pmt_lab.simulators.caliper import CaliperSimulator
from pmt_lab.simulators.faults import FaultPlan
from pmt_lab.simulators.lamp import Dc2200Simulator, Pm100Simulator
from pmt_lab.simulators.printer import PrinterSimulator
from pmt_lab.simulators.server import InProcessTransport


@dataclass
class SimulatedBench:
    """Simulators (the lab side) and drivers (the station side) of one bench."""

    clock: Clock
    balance_sim: BalanceSimulator
    lamp_sim: Dc2200Simulator
    radiometer_sim: Pm100Simulator
    caliper_sim: CaliperSimulator
    printer_sim: PrinterSimulator | None
    balance: MettlerToledoBalance
    lamp: ThorlabsDC2200
    radiometer: ThorlabsPM100
    caliper: MitutoyoCaliper

    async def open(self) -> None:
        """Open every driver (the lamp ends in its verified safe state)."""
        await self.balance.open()
        await self.lamp.open()
        await self.radiometer.open()
        await self.caliper.open()

    async def close(self) -> None:
        """Safe state, then close every driver."""
        try:
            await self.lamp.safe_state()
        finally:
            for driver in (self.balance, self.lamp, self.radiometer, self.caliper):
                await driver.close()


def build_bench(
    settings: Settings, clock: Clock, *, usb_folder: Path | None = None
) -> SimulatedBench:
    """Build the simulated bench for ``settings`` on ``clock``.

    Parameters
    ----------
    settings
        Station config; each section's ``sim_seed``, ``sim_faults`` and timeouts are used
        whatever its ``url``.
    clock
        Shared simulator time (a :class:`~pmt_lab.clock.VirtualClock` for dry runs).
    usb_folder
        Folder the simulated printer watches (default ``printer.usb_folder``; no printer
        simulator when neither is set).
    """
    b, lamp_cfg, meter_cfg, cal = (
        settings.balance,
        settings.lamp,
        settings.radiometer,
        settings.caliper,
    )
    balance_sim = BalanceSimulator(clock, seed=b.sim_seed, faults=FaultPlan(b.sim_faults))
    lamp_sim = Dc2200Simulator(
        clock,
        current_limit=lamp_cfg.max_current,
        seed=lamp_cfg.sim_seed,
        faults=FaultPlan(lamp_cfg.sim_faults),
    )
    radiometer_sim = Pm100Simulator(
        lamp_sim,
        sensor_area=meter_cfg.sensor_area,
        seed=meter_cfg.sim_seed,
        faults=FaultPlan(meter_cfg.sim_faults),
    )
    caliper_sim = CaliperSimulator(seed=cal.sim_seed, faults=FaultPlan(cal.sim_faults))
    folder = usb_folder or settings.printer.usb_folder
    printer_sim = (
        PrinterSimulator(
            folder,
            clock,
            get_profile(settings.printer.profile),
            faults=FaultPlan(settings.printer.sim_faults),
        )
        if folder is not None
        else None
    )
    return SimulatedBench(
        clock=clock,
        balance_sim=balance_sim,
        lamp_sim=lamp_sim,
        radiometer_sim=radiometer_sim,
        caliper_sim=caliper_sim,
        printer_sim=printer_sim,
        balance=MettlerToledoBalance(
            InProcessTransport(balance_sim, "balance"),
            timeout=b.timeout,
            stable_timeout=b.stable_timeout,
        ),
        lamp=ThorlabsDC2200(
            InProcessTransport(lamp_sim, "lamp"),
            timeout=lamp_cfg.timeout,
            max_current=lamp_cfg.max_current,
        ),
        radiometer=ThorlabsPM100(
            InProcessTransport(radiometer_sim, "radiometer"),
            sensor_area=meter_cfg.sensor_area,
            wavelength=meter_cfg.wavelength,
            timeout=meter_cfg.timeout,
        ),
        caliper=MitutoyoCaliper(InProcessTransport(caliper_sim, "caliper"), timeout=cal.timeout),
    )
