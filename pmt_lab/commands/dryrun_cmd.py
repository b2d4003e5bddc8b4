"""``pmt-lab dry-run``: the whole protocol on simulated devices, recorded in the database."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time

from pmt_lab.commands.bounds import whole
from pmt_lab.commands.common import (
    add_db_option,
    add_json_option,
    load_from_args,
    open_db_from_args,
)
from pmt_lab.dryrun import DryRunConfig, DryRunResult, run_dry
from pmt_lab.protocols.engine import EngineEvent


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``dry-run``."""
    parser = subparsers.add_parser(
        "dry-run", help="run the whole PMT protocol on simulated devices (virtual clock)"
    )
    parser.add_argument(
        "--target",
        default="dome",
        help="dome, saddle, gyroid, a mesh file, or calibration-pattern (default: dome)",
    )
    parser.add_argument("--perimeter", choices=("none", "partial", "full"), default="none")
    parser.add_argument(
        "--seed", type=whole(0, 2**32 - 1), default=0, help="seed of the simulated bench"
    )
    add_db_option(parser)
    add_json_option(parser)
    parser.set_defaults(handler=run)


class ProgressPrinter:
    """Step-by-step progress on stderr: protocol time next to wall time."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.protocol_now = 0.0
        self._last_bar = ""

    def _stamp(self) -> str:
        hours = self.protocol_now / 3600.0
        return f"[protocol {hours:6.2f} h | wall {time.perf_counter() - self.start:5.1f} s]"

    def __call__(self, event: EngineEvent) -> None:
        self.protocol_now = event.protocol_time
        if event.kind == "progress":
            total = float(event.payload.get("total") or 0.0)
            done = float(event.payload.get("done") or 0.0)
            if sys.stderr.isatty() and total > 0:
                width = 24
                filled = int(width * done / total)
                bar = f"\r  {event.payload.get('label', '')[:28]:<28} [{'#' * filled:<{width}}]"
                if bar != self._last_bar:
                    sys.stderr.write(bar)
                    self._last_bar = bar
            return
        if event.kind in (
            "step.started",
            "step.resumed",
            "step.completed",
            "step.fault",
            "step.interrupted",
            "run.suspended",
            "run.completed",
            "run.aborted",
            "mass_constancy",
        ):
            if self._last_bar:
                sys.stderr.write("\n")
                self._last_bar = ""
            detail = event.payload.get("reason") or event.payload.get("error") or ""
            if event.kind == "step.completed":
                detail = f"{float(event.payload.get('protocol_seconds', 0)) / 60:.1f} min"
            sys.stderr.write(f"{self._stamp()} {event.step or 'run'}: {event.kind} {detail}\n")

    def note(self, message: str) -> None:
        """A line from the simulated bench (the film's forward model)."""
        sys.stderr.write(f"{self._stamp()}   film: {message}\n")


def print_summary(result: DryRunResult) -> None:
    """The human-readable summary."""
    print(f"dry run {result.run_id}: sample {result.sample_label} — {result.status}")
    print(
        f"  protocol time {result.protocol_seconds / 3600:.2f} h in {result.wall_seconds:.1f} s "
        "wall"
    )
    print(f"  exposed: {result.bitmap}")
    for step in result.steps:
        secs = step["protocol_seconds"]
        shown = "-" if secs is None else f"{secs / 60:9.1f} min"
        print(f"  {step['name']:<18} {step['status']:<10} {shown}")
    print(f"  {result.measurements} measurements recorded")
    if result.table1_row:
        print("  Table 1 row (mm):  step  irr     non")
        for number, regions in sorted(result.table1_row.items()):
            irr = f"{regions['irr']:.2f}" if "irr" in regions else "—"
            non = f"{regions['non']:.2f}" if "non" in regions else "—"
            print(f"                    {number:>4}  {irr:<7} {non}")
    if result.exposure:
        e = result.exposure
        print(
            f"  exposure: {e['filename']} sha256 {e['file_sha256'][:12]}…, planned "
            f"{e['planned']:g} s, measured {e['measured']:g} s, pitch {e['pixel_pitch_x']} mm"
        )
    if result.morph:
        m = result.morph["report"]
        print(
            f"  film (simulated): {m['vertices']} vertices, {m['iterations']} Newton steps in "
            f"{m['seconds']:.1f} s, max rod strain {100 * m['max_rod_strain']:.2f} %"
            f"{'' if m['converged'] else ' — NOT converged'}"
        )
        print(f"    {result.morph['note']}")
    if result.evaluation:
        ev = result.evaluation
        print(
            f"  scan vs {ev['target']}: mean deviation {ev['mean_deviation_pct']:.2f} % "
            f"({ev['mean_deviation_mm']:.2f} mm), max {ev['max_deviation_pct']:.2f} % of the "
            f"{ev['diagonal_mm']:.1f} mm diagonal"
        )


def run(args: argparse.Namespace) -> int:
    """Run the dry run."""
    db, actor = open_db_from_args(args)
    progress = ProgressPrinter()
    config = DryRunConfig(seed=args.seed, target=args.target, perimeter=args.perimeter)
    try:
        result = asyncio.run(
            run_dry(
                db,
                load_from_args(args).settings,
                actor,
                config=config,
                listener=progress,
                notes=progress.note,
            )
        )
    finally:
        db.dispose()
    report(result, args.json)
    return 0 if result.status == "completed" else 1


def report(result: DryRunResult, as_json: bool) -> None:
    """Print the result as the contract's JSON object or as a summary."""
    if as_json:
        print(json.dumps(result.as_json()))
    else:
        print_summary(result)
