"""``pmt-lab status``: what this station is configured to use, at a glance."""

from __future__ import annotations

import argparse
import json

from pmt_lab.commands.common import add_db_option, add_json_option, load_from_args


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``status`` command."""
    parser = subparsers.add_parser("status", help="show the station's config, database and devices")
    add_db_option(parser)
    add_json_option(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Print the station status."""
    loaded = load_from_args(args)
    settings = loaded.settings
    devices = {
        "balance": settings.balance.url,
        "lamp": settings.lamp.url,
        "radiometer": settings.radiometer.url,
        "printer": settings.printer.profile,
        "caliper": settings.caliper.url,
    }
    status = {
        "station": settings.station.name,
        "operator": settings.station.operator,
        "config_file": str(loaded.file),
        "config_file_exists": loaded.file_exists,
        "database": settings.database_shown(),
        "devices": devices,
    }
    if args.json:
        print(json.dumps(status))
        return 0
    file_note = "" if loaded.file_exists else "  (not present: defaults apply)"
    print(f"station   {status['station']}  (operator {status['operator']})")
    print(f"config    {loaded.file}{file_note}")
    print(f"database  {status['database']}")
    for name, where in devices.items():
        label = "SIMULATED" if where == "sim" else where
        print(f"{name:<9} {label}")
    return 0
