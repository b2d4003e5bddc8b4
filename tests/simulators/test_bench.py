"""A dry run of the device side of the PMT protocol on a virtual clock: swelling to constant
mass, exposure through the printer simulator, post-cure dose from the radiometer."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np
import pytest

from pmt_lab.clock import VirtualClock
from pmt_lab.config import Settings
from pmt_lab.drivers.printer.job import ExposureFlow, build_job
from pmt_lab.printers import get_profile
from pmt_lab.simulators.bench import build_bench
from pmt_lab.simulators.physics import SwellingFilm


async def test_dry_run_of_the_device_steps(tmp_path: Path) -> None:
    wall_start = time.monotonic()
    stick = tmp_path / "stick"
    stick.mkdir()
    clock = VirtualClock()
    bench = build_bench(Settings(), clock, usb_folder=stick)
    await bench.open()
    try:
        # 1. Measure the coupon.
        assert abs((await bench.caliper.measure("coupon width")).value - 20.0) < 0.05
        # 2. Swell until three consecutive hourly weighings agree within 0.1 %.
        film = SwellingFilm(immersed_at=clock.monotonic())
        masses: list[float] = []
        while True:
            await clock.sleep(3600)
            bench.balance_sim.place_film(film)  # blotted film put on the pan
            masses.append((await bench.balance.weigh()).mass)
            bench.balance_sim.remove()
            recent = masses[-3:]
            if len(recent) == 3 and (max(recent) - min(recent)) / max(recent) < 1e-3:
                break
            assert len(masses) < 48
        hours = clock.monotonic() / 3600
        assert 8 < hours < 20
        assert masses[-1] == pytest.approx(film.equilibrium_mass, rel=2e-3)
        # 3–4. Expose the pattern through the (simulated) printer.
        assert bench.printer_sim is not None
        printer = bench.printer_sim
        pending: list[asyncio.Task[object]] = []

        async def operator(question: str) -> bool:
            if "press Print" in question:
                pending.append(asyncio.create_task(printer.press_print("sample.pm3n")))
                await asyncio.sleep(0)
            return True

        profile = get_profile("photon-mono-2")
        design = np.zeros(profile.shape, dtype=bool)
        design[1000:1500, 1000:3000] = True
        job = build_job(profile, design, 85.0, "sample")
        flow = ExposureFlow(clock, operator, stick)
        flow.deliver(job)
        record = await flow.expose(job)
        await asyncio.gather(*pending)
        assert record.measured_exposure == pytest.approx(85.0)
        assert printer.exposures[0].exposed_for == pytest.approx(85.0)
        # 7. Post-cure: 5 min at the configured current; integrate the radiometer's dose.
        await bench.lamp.set_current(0.7)
        await bench.lamp.set_output(True)
        dose = 0.0
        for _ in range(300):
            dose += (await bench.radiometer.read()).irradiance * 1.0 / 1000.0  # J/cm²
            await clock.sleep(1.0)
        await bench.lamp.safe_state()
        assert not bench.lamp_sim.output_on
        assert dose == pytest.approx(6.0, rel=0.05)  # ≈ 20 mW/cm² × 300 s, minus warm-up droop
    finally:
        await bench.close()
    assert time.monotonic() - wall_start < 20
