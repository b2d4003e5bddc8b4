"""``pmt-lab devices check``: open every configured instrument, identify it, leave it safe.

Real instruments are reached through the URL in their config section; ``sim`` ones through
an in-process simulator (so the command also shows what the station would do in a dry run).
Exit 0 when every device answered, 1 when any failed (each failure says why).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
from typing import Any

from pmt_lab.commands.common import add_json_option, load_from_args
from pmt_lab.config import Settings
from pmt_lab.errors import PmtLabError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``devices check``."""
    parser = subparsers.add_parser("devices", help="check the configured instruments")
    sub = parser.add_subparsers(dest="devices_command", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="open, identify and safe every configured device")
    add_json_option(check)
    check.set_defaults(handler=run_check)


async def _balance(settings: Settings) -> str:
    from pmt_lab.drivers.connect import balance_from_config
    from pmt_lab.drivers.mt_sics import MettlerToledoBalance

    section = settings.balance
    if section.url == "sim":
        from pmt_lab.clock import VirtualClock
        from pmt_lab.simulators.balance import BalanceSimulator
        from pmt_lab.simulators.server import InProcessTransport

        sim = BalanceSimulator(VirtualClock(), seed=section.sim_seed)
        driver = MettlerToledoBalance(InProcessTransport(sim, "balance"), timeout=section.timeout)
    else:
        driver = balance_from_config(section)
    async with driver:
        assert driver.info is not None
        reading = await driver.weigh_immediately()
        state = "stable" if reading.stable else "dynamic"
        return (
            f"{driver.info.model} S/N {driver.info.serial_number}, {len(driver.info.commands)} "
            f"commands; reads {reading.mass:.4f} g ({state})"
        )


async def _lamp(settings: Settings) -> tuple[str, Any]:
    from pmt_lab.drivers.connect import lamp_from_config
    from pmt_lab.drivers.dc2200 import ThorlabsDC2200

    section = settings.lamp
    sim = None
    if section.url == "sim":
        from pmt_lab.clock import VirtualClock
        from pmt_lab.simulators.lamp import Dc2200Simulator
        from pmt_lab.simulators.server import InProcessTransport

        sim = Dc2200Simulator(VirtualClock(), seed=section.sim_seed)
        driver = ThorlabsDC2200(
            InProcessTransport(sim, "lamp"),
            timeout=section.timeout,
            max_current=section.max_current,
        )
    else:
        driver = lamp_from_config(section)
    async with driver:
        status = await driver.status()
        assert driver.identity is not None
        text = (
            f"DC2200 S/N {driver.identity.serial_number}, output off (read back), limit "
            f"{status.current_limit:g} A"
        )
        return text, sim


async def _radiometer(settings: Settings, lamp_sim: Any) -> str:
    from pmt_lab.drivers.connect import radiometer_from_config
    from pmt_lab.drivers.pm100 import ThorlabsPM100

    section = settings.radiometer
    if section.url == "sim":
        from pmt_lab.clock import VirtualClock
        from pmt_lab.simulators.lamp import Dc2200Simulator, Pm100Simulator
        from pmt_lab.simulators.server import InProcessTransport

        lamp = lamp_sim or Dc2200Simulator(VirtualClock())
        sim = Pm100Simulator(lamp, sensor_area=section.sensor_area, seed=section.sim_seed)
        driver = ThorlabsPM100(
            InProcessTransport(sim, "radiometer"),
            sensor_area=section.sensor_area,
            wavelength=section.wavelength,
            timeout=section.timeout,
        )
    else:
        driver = radiometer_from_config(section)
    async with driver:
        reading = await driver.read()
        assert driver.identity is not None
        return (
            f"{driver.identity.model} with {driver.sensor} at {driver.wavelength:g} nm: "
            f"{reading.irradiance:.3f} mW/cm² (lamp off)"
        )


async def _caliper(settings: Settings) -> str:
    from pmt_lab.drivers.caliper import MitutoyoCaliper
    from pmt_lab.drivers.connect import caliper_from_config

    section = settings.caliper
    if section.url == "manual":
        return "manual entry (no readout configured)"
    if section.url == "sim":
        from pmt_lab.simulators.caliper import CaliperSimulator
        from pmt_lab.simulators.server import InProcessTransport

        driver = MitutoyoCaliper(
            InProcessTransport(CaliperSimulator(seed=section.sim_seed), "caliper"),
            timeout=section.timeout,
        )
    else:
        driver = caliper_from_config(section)
    await driver.open()
    try:
        return f"reads {await driver.read():.2f} mm"
    finally:
        await driver.close()


def _printer(settings: Settings) -> str:
    from pmt_lab.printers import get_profile, pitch_note

    profile = get_profile(settings.printer.profile)
    folder = settings.printer.usb_folder
    if folder is None:
        where = "no usb_folder set (the operator is asked for one)"
    elif not folder.is_dir():
        raise PmtLabError(f"usb_folder {folder} does not exist (stick not mounted?)")
    elif not os.access(folder, os.W_OK):
        raise PmtLabError(f"usb_folder {folder} is not writable")
    else:
        where = f"writes .{profile.file_format} to {folder}"
    return f"{pitch_note(profile)} {where}"


async def _check_all(settings: Settings) -> list[dict[str, str]]:
    rows: list[dict[str, str]] = []

    async def one(name: str, url: str, coro: Any) -> Any:
        try:
            result = await asyncio.wait_for(coro, 30)
        except (PmtLabError, TimeoutError) as exc:
            rows.append({"device": name, "url": url, "ok": "no", "detail": str(exc) or "timeout"})
            return None
        text, extra = result if isinstance(result, tuple) else (result, None)
        rows.append({"device": name, "url": url, "ok": "yes", "detail": text})
        return extra

    await one("balance", settings.balance.url, _balance(settings))
    lamp_sim = await one("lamp", settings.lamp.url, _lamp(settings))
    await one("radiometer", settings.radiometer.url, _radiometer(settings, lamp_sim))
    await one("caliper", settings.caliper.url, _caliper(settings))
    try:
        rows.append(
            {
                "device": "printer",
                "url": settings.printer.profile,
                "ok": "yes",
                "detail": _printer(settings),
            }
        )
    except PmtLabError as exc:
        rows.append(
            {"device": "printer", "url": settings.printer.profile, "ok": "no", "detail": str(exc)}
        )
    return rows


def run_check(args: argparse.Namespace) -> int:
    """Check every device; exit 1 if any failed."""
    settings = load_from_args(args).settings
    rows = asyncio.run(_check_all(settings))
    failed = [r for r in rows if r["ok"] != "yes"]
    if args.json:
        print(json.dumps({"ok": not failed, "devices": rows}))
    else:
        for row in rows:
            mark = "ok  " if row["ok"] == "yes" else "FAIL"
            print(f"{mark} {row['device']:<10} {row['url']:<40} {row['detail']}")
    return 1 if failed else 0
