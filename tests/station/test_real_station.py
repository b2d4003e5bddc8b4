"""The real-station composition root, against simulators reached like instruments.

``open_real_station`` builds drivers from URLs in the config; here the URLs point at
simulators served on loopback sockets, so this is the bench code path end to end.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pmt_lab.clock import SystemClock, VirtualClock
from pmt_lab.config import load_settings
from pmt_lab.drivers.printer.anycubic import read_photon
from pmt_lab.errors import BadInputError
from pmt_lab.simulators.balance import BalanceSimulator
from pmt_lab.simulators.lamp import Dc2200Simulator, Pm100Simulator
from pmt_lab.simulators.server import serve_socket
from pmt_lab.station import open_real_station


async def test_real_station_from_config_urls(tmp_path: Path) -> None:
    sim_clock = VirtualClock()
    balance_sim = BalanceSimulator(sim_clock, seed=1)
    balance_sim.place(1.2345)
    lamp_sim = Dc2200Simulator(sim_clock, seed=2)
    servers = [
        await serve_socket(balance_sim),
        await serve_socket(lamp_sim),
        await serve_socket(Pm100Simulator(lamp_sim, seed=3)),
    ]
    usb = tmp_path / "stick"
    usb.mkdir()
    settings = load_settings(
        overrides={
            "balance.url": servers[0].url,
            "lamp.url": servers[1].url,
            "radiometer.url": servers[2].url,
            "printer.usb_folder": str(usb),
        }
    ).settings
    bitmap = np.zeros((2560, 4096), dtype=bool)
    bitmap[1000:1100, 2000:2300] = True
    try:
        station = await open_real_station(settings, SystemClock(), bitmap)
        async with station:
            assert not station.simulated and [d.name for d in station.devices] == [
                "balance",
                "lamp",
                "radiometer",
                "printer",
            ]
            reading = await station.balance.driver.weigh_immediately()
            assert reading.mass == pytest.approx(1.2345, abs=0.05)  # still settling
            await station.lamp.switch_on()
            assert await station.lamp.driver.is_on()
            assert await station.radiometer.irradiance() > 0
            delivery = await station.printer.deliver_job(85.0)
            job = read_photon((usb / delivery.filename).read_bytes())
            assert job.layers[0].exposure_time == 85.0 and delivery.pixel_pitch_x == 0.035
        assert not lamp_sim.output_on  # leaving the station switched it off
    finally:
        for server in servers:
            await server.close()


async def test_real_station_needs_real_urls_and_a_stick(tmp_path: Path) -> None:
    settings = load_settings().settings  # every device "sim"
    with pytest.raises(BadInputError, match="is not a real instrument"):
        await open_real_station(settings, SystemClock())
