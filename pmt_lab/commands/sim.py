"""``pmt-lab sim balance|lamp|printer [--listen URL]``: run a device simulator standalone.

The simulator speaks the device's own bytes on a pty (``--listen pty``; the path is printed)
or a loopback socket (``--listen socket://127.0.0.1:PORT``; port 0 picks a free one), so the
station — or any terminal program — can talk to it as to the real instrument. Seed, speed
and faults default to the device's config section (``sim_seed``, ``sim_speed``,
``sim_faults``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
from pathlib import Path
from typing import Any

from pmt_lab.clock import ScaledClock
from pmt_lab.commands.bounds import real, whole
from pmt_lab.commands.common import load_from_args
from pmt_lab.config import DeviceSection, PrinterSection
from pmt_lab.errors import BadInputError

FAULTS = ("disconnect", "timeout", "garbage", "busy", "overload", "never-stable")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``sim``."""
    parser = subparsers.add_parser("sim", help="run a device simulator on a pty or socket")
    parser.add_argument("device", choices=["balance", "lamp", "printer"], help="what to simulate")
    parser.add_argument(
        "--listen",
        metavar="URL",
        default="pty",
        help="'pty' (default; prints the device path) or socket://127.0.0.1:PORT",
    )
    parser.add_argument(
        "--seed", type=whole(0, 2**32 - 1), help="noise seed (default: config sim_seed)"
    )
    parser.add_argument(
        "--speed",
        type=real(0.0, 1e6, low_open=True),
        help="clock seconds per wall second (default: config sim_speed)",
    )
    parser.add_argument(
        "--fault",
        action="append",
        choices=FAULTS,
        help="inject this fault from the start (repeatable; default: config sim_faults)",
    )
    parser.add_argument(
        "--duration",
        type=real(0.0, 1e7, low_open=True, unit="s"),
        metavar="S",
        help="stop after S wall seconds (default: Ctrl-C)",
    )
    balance = parser.add_argument_group("balance")
    balance.add_argument(
        "--load",
        type=real(0.0, 1e5, unit="g"),
        metavar="G",
        help="static load on the pan in g",
    )
    balance.add_argument(
        "--film", action="store_true", help="a swelling parent-film coupon on the pan from t = 0"
    )
    lamp = parser.add_argument_group("lamp")
    lamp.add_argument(
        "--radiometer-listen",
        metavar="URL",
        help="also serve a PM100 radiometer looking at this lamp ('pty' or socket URL)",
    )
    printer = parser.add_argument_group("printer")
    printer.add_argument("--usb-folder", metavar="DIR", help="the stick folder to watch")
    printer.add_argument(
        "--auto-print", action="store_true", help="expose each new file at once (no console)"
    )
    parser.set_defaults(handler=run)


def _check_listen(url: str, option: str) -> int | None:
    """Return the socket port, or None for a pty; BadInputError otherwise."""
    if url == "pty":
        return None
    prefix = "socket://"
    host, _, port = url.removeprefix(prefix).rpartition(":")
    if not url.startswith(prefix) or host not in ("127.0.0.1", "localhost") or not port.isdecimal():
        raise BadInputError(
            f"{option} {url!r}: use 'pty' or socket://127.0.0.1:PORT (loopback only)"
        )
    number = int(port)
    if number > 65535:
        raise BadInputError(f"{option} {url!r}: port must be 0–65535")
    return number


async def _serve(device: Any, url: str, option: str) -> Any:
    from pmt_lab.simulators.server import serve_pty, serve_socket

    port = _check_listen(url, option)
    return await (serve_pty(device) if port is None else serve_socket(device, port))


def run(args: argparse.Namespace) -> int:
    """Build the simulator and serve it until Ctrl-C or ``--duration``."""
    settings = load_from_args(args).settings
    section: DeviceSection | PrinterSection
    if args.device == "balance":
        section = settings.balance
    elif args.device == "lamp":
        section = settings.lamp
    else:
        section = settings.printer
    _check_listen(args.listen, "--listen")
    if args.radiometer_listen:
        _check_listen(args.radiometer_listen, "--radiometer-listen")
    if args.speed is not None and not args.speed > 0:
        raise BadInputError(f"--speed {args.speed}: must be > 0")
    if args.seed is not None and args.seed < 0:
        raise BadInputError(f"--seed {args.seed}: must be >= 0")
    folder: Path | None = None
    if args.device == "printer":
        chosen = args.usb_folder or settings.printer.usb_folder
        if chosen is None:
            raise BadInputError("sim printer needs --usb-folder DIR (or printer.usb_folder)")
        folder = Path(chosen)
        if not folder.is_dir():
            raise BadInputError(f"--usb-folder {folder}: not a folder")
    options = {
        "seed": args.seed if args.seed is not None else _config_seed(section),
        "speed": section.sim_speed if args.speed is None else args.speed,
        "faults": list(section.sim_faults if args.fault is None else args.fault),
    }
    try:
        asyncio.run(_main(args, settings, options, folder))
    except KeyboardInterrupt:
        sys.stderr.write("pmt-lab: simulator stopped\n")
    return 0


def _config_seed(section: DeviceSection | PrinterSection) -> int:
    return section.sim_seed if isinstance(section, DeviceSection) else 0


async def _main(
    args: argparse.Namespace, settings: Any, options: dict[str, Any], folder: Path | None
) -> None:
    from pmt_lab.printers import get_profile
    from pmt_lab.simulators.balance import BalanceSimulator
    from pmt_lab.simulators.faults import FaultPlan
    from pmt_lab.simulators.lamp import Dc2200Simulator, Pm100Simulator
    from pmt_lab.simulators.physics import SwellingFilm
    from pmt_lab.simulators.printer import PrinterConsole, PrinterSimulator

    clock = ScaledClock(options["speed"])
    faults = FaultPlan(options["faults"])
    servers = []
    tasks: list[asyncio.Task[None]] = []
    what = f"speed {options['speed']:g}, seed {options['seed']}"
    if options["faults"]:
        what += f", faults {','.join(options['faults'])}"
    if args.device == "balance":
        balance = BalanceSimulator(clock, seed=options["seed"], faults=faults)
        if args.film:
            balance.place_film(SwellingFilm(immersed_at=clock.monotonic()))
        elif args.load is not None:
            balance.place(args.load)
        servers.append(await _serve(balance, args.listen, "--listen"))
        print(f"balance simulator (MT-SICS, CR LF) on {servers[0].url} ({what})", flush=True)
    elif args.device == "lamp":
        lamp = Dc2200Simulator(clock, seed=options["seed"], faults=faults)
        servers.append(await _serve(lamp, args.listen, "--listen"))
        print(f"lamp simulator (DC2200 SCPI, LF) on {servers[0].url} ({what})", flush=True)
        if args.radiometer_listen:
            meter = Pm100Simulator(lamp, seed=options["seed"] + 1)
            servers.append(await _serve(meter, args.radiometer_listen, "--radiometer-listen"))
            print(f"radiometer simulator (PM100 SCPI, LF) on {servers[1].url}", flush=True)
    else:
        assert folder is not None
        printer = PrinterSimulator(
            folder, clock, get_profile(settings.printer.profile), faults=faults
        )
        tasks.append(asyncio.create_task(printer.watch(auto_print=args.auto_print)))
        servers.append(await _serve(PrinterConsole(printer), args.listen, "--listen"))
        print(
            f"printer simulator ({printer.profile.key}) watching {folder}; console on "
            f"{servers[0].url} ({what})",
            flush=True,
        )
    try:
        if args.duration is not None:
            await asyncio.sleep(args.duration)
        else:
            await asyncio.Event().wait()
    finally:
        for task in tasks:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        for server in servers:
            await server.close()
