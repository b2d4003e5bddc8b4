"""``pmt-lab design T``: inverse design from a target to bitmap, crease pattern and report."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pmt_lab.commands.common import add_json_option
from pmt_lab.design.materials import PERIMETER_MODES
from pmt_lab.design.printer import DEFAULT_PRINTER, PRINTERS
from pmt_lab.design.targets import BUILTIN_TARGETS


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``design`` command."""
    parser = subparsers.add_parser(
        "design", help="design the exposure bitmap and crease pattern for a target surface"
    )
    parser.add_argument("target", help=f"{', '.join(BUILTIN_TARGETS)} or a mesh file (STL/OBJ/PLY)")
    parser.add_argument("--perimeter", choices=PERIMETER_MODES, default="none")
    parser.add_argument("--printer", choices=sorted(PRINTERS), default=DEFAULT_PRINTER)
    parser.add_argument("--out", metavar="DIR", help="output folder (default: ./design-TARGET)")
    parser.add_argument("--rings", type=int, help="built-in targets: hexagonal rings (cell count)")
    parser.add_argument(
        "--diagonal", type=float, help="built-in targets: bounding-box diagonal, mm"
    )
    parser.add_argument("--remesh", type=float, metavar="MM", help="subdivide to this edge length")
    parser.add_argument("--shrink", type=float, default=0.45, help="tessellation shrink (0-0.5)")
    parser.add_argument("--apex-offset", type=float, help="fix the apex offset (else searched)")
    parser.add_argument("--truncate", type=float, default=0.0, help="truncated stars: cap size")
    parser.add_argument("--twist", type=float, default=0.0, help="truncated stars: twist, degrees")
    parser.add_argument("--rod-width", type=float, default=0.25, help="rod width on the LCD, mm")
    parser.add_argument("--end-mode", choices=("joined", "gapped"), default="joined")
    parser.add_argument("--end-gap", type=float, default=0.15, help="gapped rod ends: gap, mm")
    parser.add_argument(
        "--partial-placement",
        choices=("ends", "centre"),
        default="ends",
        help="partial perimeter: rod pieces at the segment ends or one in its middle",
    )
    parser.add_argument(
        "--budget-fill", type=float, default=0.98, help="aimed pattern ratio as a fraction of 1/s"
    )
    parser.add_argument(
        "--correct",
        type=int,
        default=0,
        metavar="N",
        help="closed-loop correction with the forward morph model: N iterations",
    )
    parser.add_argument(
        "--morph-resolution",
        default="coarse",
        help="forward-model resolution for --correct: coarse, fine or an edge length in mm",
    )
    add_json_option(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Run one design and write its files."""
    # The solver and exporters load scipy, shapely and trimesh: only when designing.
    from pmt_lab.design.exports import write_all
    from pmt_lab.design.pipeline import DesignParameters, design
    from pmt_lab.design.targets import builtin_target, load_target, remesh
    from pmt_lab.errors import BadInputError
    from pmt_lab.morph import Resolution, resolution_edges

    start = time.perf_counter()

    def progress(message: str) -> None:
        sys.stderr.write(f"design: {message}\n")

    resolution: Resolution = "coarse"
    if args.correct:
        # checked before designing: a typo should not cost a design
        if not 0 < args.correct <= 20:
            raise BadInputError(f"--correct must be in 1..20, got {args.correct}")
        try:
            resolution = float(args.morph_resolution)
        except ValueError:
            resolution = args.morph_resolution
        resolution_edges(resolution)

    if args.target in BUILTIN_TARGETS:
        kwargs: dict[str, float] = {}
        if args.rings is not None:
            kwargs["rings"] = args.rings
        if args.diagonal is not None:
            kwargs["diagonal"] = args.diagonal
        target = builtin_target(args.target, **kwargs)
        name = args.target
    else:
        target = load_target(args.target)
        name = Path(args.target).stem
    if args.remesh is not None:
        target = remesh(target, args.remesh)
    progress(f"target {target.name}: {len(target.faces)} faces, diagonal {target.diagonal:.1f} mm")
    params = DesignParameters(
        perimeter=args.perimeter,
        printer=args.printer,
        shrink=args.shrink,
        apex_offset=args.apex_offset,
        rod_width=args.rod_width,
        end_mode=args.end_mode,
        end_gap=args.end_gap,
        placement=args.partial_placement,
        budget_fill=args.budget_fill,
        truncate=args.truncate,
        twist_deg=args.twist,
    )
    result = design(target, params, progress)
    correction = None
    if args.correct:
        from pmt_lab.morph.correct import correct

        correction = correct(result, args.correct, resolution=resolution, progress=progress)
        result = correction.design
    out_dir = Path(args.out) if args.out else Path(f"design-{name}")
    files = write_all(result, out_dir)
    seconds = time.perf_counter() - start
    w, h = result.lcd_size
    summary: dict[str, object] = {
        "target": target.name,
        "perimeter": params.perimeter,
        "printer": params.printer,
        "pattern_size_mm": [w, h],
        "pattern_to_target_ratio": result.pattern_ratio,
        "budget_ok": result.budget_ok,
        "solver": {
            "iterations": result.solution.iterations,
            "developability_residual_rad": result.solution.developability_residual,
        },
        "files": files,
        "seconds": seconds,
    }
    if correction is not None:
        summary["correction"] = {
            "iterations": args.correct,
            "best_iteration": correction.best_iteration,
            "deviation_per_iteration": correction.history,
        }
    progress(f"wrote {out_dir} in {seconds:.1f} s")
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"target    {target.name} ({params.perimeter} perimeter, {params.printer})")
        print(f"pattern   {w:.1f} × {h:.1f} mm on the LCD, ratio {result.pattern_ratio:.3f}")
        print(
            f"solver    {result.solution.iterations} iterations, developability "
            f"{result.solution.developability_residual:.1e} rad"
        )
        for key, path in files.items():
            print(f"{key:<9} {path if path else '(not written)'}")
    return 0
