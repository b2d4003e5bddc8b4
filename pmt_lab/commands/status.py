"""``pmt-lab status``: what this station is configured to use, at a glance, and what its
bench is doing (the run the TUI that holds the bench shows, for a lab dashboard)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from pmt_lab.bench_lock import live_status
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
    bench = live_status(settings.database.data_dir, settings.station.name)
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
        "bench": bench,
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
    if bench is not None:
        print(f"bench     held by {bench['held_by']}: {_describe_run(bench)}")
    return 0


def _describe_run(bench: dict[str, Any]) -> str:
    """``run 3 S-1 RUNNING, Swelling…: until weighing 4, 12 min left`` from a live status."""
    if bench.get("run_id") is None:
        return "no run"
    text = f"run {bench['run_id']} {bench.get('sample') or ''} {str(bench['status']).upper()}"
    if bench.get("step_title"):
        text += f", {bench['step_title']}"
    countdown = bench.get("countdown")
    if countdown:
        text += f": {countdown['label']}, {countdown['left_s'] / 60:.0f} min left"
    if bench.get("waiting_for"):
        text += f"; waiting for: {bench['waiting_for']}"
    return text
