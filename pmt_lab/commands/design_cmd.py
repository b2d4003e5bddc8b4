"""``pmt-lab design T``: inverse design from a target to bitmap, crease pattern and report.

Shrink ratios (``--ratios``): ``auto`` takes Table 2 of the specimens measured in the
configured database when it holds enough of them, else the paper's values (a missing
database file is not created for this); ``calibration`` insists on the database's;
``paper`` forces the paper's. The ratios used and where they came from go into the
JSON output and ``design.json``.

Storing: when a database is configured — a ``database.url`` that is not SQLite, or a
SQLite file that exists (the embedded default included; a missing file is not created
for this) — the design is stored in it with its files, unless ``--no-store``.
``--store`` stores even when the SQLite file does not exist yet (it is created) and
``--sample ID`` also attaches the design to a sample. The files are written first; when
storing then fails they stay where they are and the command exits 1 saying so.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from pmt_lab.commands.bounds import real, whole
from pmt_lab.commands.common import (
    add_db_option,
    add_json_option,
    add_operator_option,
    database_exists,
    open_db_from_args,
)
from pmt_lab.commands.model_option import add_model_option, choose_material
from pmt_lab.design.materials import PERIMETER_MODES
from pmt_lab.design.printer import DEFAULT_PRINTER, PRINTERS
from pmt_lab.design.targets import BUILTIN_TARGETS
from pmt_lab.errors import BadInputError

if TYPE_CHECKING:
    from pmt_lab.db import Database
    from pmt_lab.db.repository import Actor
    from pmt_lab.design.frames import ShrinkRatios
    from pmt_lab.design.pipeline import Design as DesignResult

RATIO_SOURCES = ("auto", "calibration", "paper")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``design`` command."""
    parser = subparsers.add_parser(
        "design", help="design the exposure bitmap and crease pattern for a target surface"
    )
    parser.add_argument("target", help=f"{', '.join(BUILTIN_TARGETS)} or a mesh file (STL/OBJ/PLY)")
    parser.add_argument("--perimeter", choices=PERIMETER_MODES, default="none")
    parser.add_argument(
        "--full-method",
        choices=("auto", "solve", "construction"),
        default="auto",
        help="full perimeter: solve (boundary tucks held flat in the solve), construction "
        "(no boundary stars) or auto (solve, else construction; the JSON says which)",
    )
    parser.add_argument("--printer", choices=sorted(PRINTERS), default=DEFAULT_PRINTER)
    parser.add_argument("--out", metavar="DIR", help="output folder (default: ./design-TARGET)")
    parser.add_argument(
        "--rings", type=whole(1, 1000), help="built-in targets: hexagonal rings (cell count)"
    )
    parser.add_argument(
        "--diagonal",
        type=real(10.0, 400.0, unit="mm"),
        help="built-in targets: bounding-box diagonal, mm",
    )
    parser.add_argument(
        "--remesh",
        type=real(0.0, 100.0, low_open=True, unit="mm"),
        metavar="MM",
        help="subdivide to this edge length",
    )
    parser.add_argument(
        "--shrink", type=real(0.0, 0.5), default=0.45, help="tessellation shrink (0-0.5)"
    )
    parser.add_argument(
        "--apex-offset", type=real(-100.0, 100.0), help="fix the apex offset (else searched)"
    )
    parser.add_argument(
        "--truncate", type=real(0.0, 1.0), default=0.0, help="truncated stars: cap size"
    )
    parser.add_argument(
        "--twist", type=real(-180.0, 180.0), default=0.0, help="truncated stars: twist, degrees"
    )
    parser.add_argument(
        "--rod-width",
        type=real(0.0, 10.0, low_open=True, unit="mm"),
        default=0.25,
        help="rod width on the LCD, mm",
    )
    parser.add_argument(
        "--cells",
        type=whole(1, 100_000),
        metavar="N",
        help="resample into about N cells (triangles)",
    )
    parser.add_argument(
        "--cell-size",
        type=real(0.0, 100.0, low_open=True, unit="mm"),
        metavar="MM",
        help="resample into cells of this edge length (mesh files default to the paper's "
        "cell, about 96 cells on a 60 mm target)",
    )
    parser.add_argument(
        "--keep-mesh",
        action="store_true",
        help="mesh files: use the file's own triangles as the cells (no resampling)",
    )
    parser.add_argument("--end-mode", choices=("joined", "gapped"), default="joined")
    parser.add_argument(
        "--end-gap",
        type=real(0.0, 10.0, unit="mm"),
        default=0.15,
        help="gapped rod ends: gap, mm",
    )
    parser.add_argument(
        "--partial-placement",
        choices=("ends", "centre"),
        default="ends",
        help="partial perimeter: rod pieces at the segment ends or one in its middle",
    )
    parser.add_argument(
        "--budget-fill",
        type=real(0.0, 10.0),
        default=0.98,
        help="aimed pattern ratio as a fraction of 1/s",
    )
    parser.add_argument(
        "--ratios",
        choices=RATIO_SOURCES,
        default="auto",
        help="shrink ratios: auto (the database's calibration when it has one, else the "
        "paper's), calibration (the database's, or fail), paper (force the paper's values)",
    )
    parser.add_argument(
        "--sample",
        metavar="ID",
        help="store the design with its files in the database and attach it to this sample "
        "(label or id)",
    )
    parser.add_argument(
        "--store",
        action="store_true",
        help="store the design in the database even if its SQLite file does not exist yet "
        "(a configured database stores it anyway)",
    )
    parser.add_argument(
        "--no-store",
        action="store_true",
        help="do not store the design in the configured database (files only)",
    )
    parser.add_argument(
        "--optimize",
        action="store_true",
        help="inverse design through the forward model: move the flat pattern until the "
        "predicted film's visible side lands on the target (adjoint quasi-Newton)",
    )
    parser.add_argument(
        "--max-iterations",
        type=int,
        default=20,
        metavar="N",
        help="--optimize: most iterations (default 20)",
    )
    parser.add_argument(
        "--max-seconds",
        type=float,
        metavar="S",
        help="--optimize: wall-time budget, s (Ctrl-C also stops it and keeps the best)",
    )
    parser.add_argument(
        "--correct",
        type=whole(0, 1000),
        default=0,
        metavar="N",
        help="alias of --optimize --max-iterations N (the old correction loop is replaced)",
    )
    parser.add_argument(
        "--morph-resolution",
        default="coarse",
        help="forward-model resolution for --optimize: coarse, fine or an edge length in mm",
    )
    add_model_option(parser)
    add_db_option(parser)
    add_operator_option(parser)
    add_json_option(parser)
    parser.set_defaults(handler=run)


def _shrink_ratios(
    args: argparse.Namespace, db: Database | None, where: str, exists: bool
) -> ShrinkRatios:
    from pmt_lab.reports.calibration import MIN_SPECIMENS, calibrated_ratios, paper_ratios

    if args.ratios == "paper":
        return paper_ratios("forced with --ratios paper")
    if db is None:
        if args.ratios == "calibration":
            raise BadInputError(
                f"--ratios calibration: there is no database at {where} to calibrate from"
            )
        return paper_ratios(f"no database at {where}")
    with db.read() as session:
        ratios = calibrated_ratios(session, where)
    if args.ratios == "calibration" and ratios.source != "calibration":
        raise BadInputError(
            f"--ratios calibration: {ratios.note.split(': ', 1)[-1]}; measure at least "
            f"{MIN_SPECIMENS} specimens through steps 2 and 6 or use --ratios auto|paper"
        )
    return ratios


def _storing(args: argparse.Namespace, exists: bool, where: str) -> tuple[bool, str | None]:
    """Whether to store the design, and why not when not."""
    if args.no_store:
        if args.sample is not None or args.store:
            raise BadInputError("--no-store contradicts --sample/--store: give one of them")
        return False, "--no-store"
    if args.sample is not None or args.store:
        return True, None
    if exists:
        return True, None
    return False, f"no database at {where}"


def run(args: argparse.Namespace) -> int:
    """Run one design and write its files; store it when a database is configured."""
    exists, where = database_exists(args)
    store, _ = _storing(args, exists, where)
    wants_db = store or args.ratios == "calibration"
    if not (wants_db or (exists and args.ratios == "auto")):
        return _run(args, None, None, None, where, exists)
    from pmt_lab.records import check_sample

    if args.ratios == "calibration" and not exists and not (args.sample or args.store):
        raise BadInputError(
            f"--ratios calibration: there is no database at {where} to calibrate from"
        )
    db, actor = open_db_from_args(args)
    try:
        # An unknown sample is bad input before any work is done.
        sample = check_sample(db, args.sample) if args.sample is not None else None
        return _run(args, db, actor, sample, where, True)
    finally:
        db.dispose()


def _store(
    db: Database,
    actor: Actor,
    result: DesignResult,
    files: dict[str, str | None],
    sample: tuple[int, str] | None,
    perimeter: str,
    out_dir: Path,
    where: str,
    prediction: tuple[float, dict[str, object]] | None = None,
) -> int:
    """Store the written design (and the correction loop's predicted deviation with its
    details); a failure keeps the files and says where they are."""
    from sqlalchemy.exc import SQLAlchemyError

    from pmt_lab.errors import WorkFailedError
    from pmt_lab.records import record_prediction, store_design

    try:
        design_id = store_design(
            db,
            actor,
            result,
            files,
            sample_id=None if sample is None else sample[0],
            perimeter=perimeter,
        )
        if prediction is not None:
            record_prediction(db, actor, design_id, *prediction)
        return design_id
    except (SQLAlchemyError, OSError) as exc:
        raise WorkFailedError(
            f"the design was written to {out_dir} but storing it in {where} failed "
            f"({type(exc).__name__}: {exc}); the files are kept — fix the database and run "
            "again, or use --no-store"
        ) from exc


def _sample_batch(db: Database | None, sample: tuple[int, str] | None) -> int | None:
    """The batch id of the design's sample (None without a sample or database)."""
    if db is None or sample is None:
        return None
    from pmt_lab.db.models import Sample

    with db.read() as session:
        row = session.get(Sample, sample[0])
        return None if row is None else row.batch_id


def _run(
    args: argparse.Namespace,
    db: Database | None,
    actor: Actor | None,
    sample: tuple[int, str] | None,
    where: str,
    exists: bool,
) -> int:
    # The solver and exporters load scipy, shapely and trimesh: only when designing.
    from pmt_lab.design.exports import write_all
    from pmt_lab.design.intake import TargetRequest, prepare_target
    from pmt_lab.design.pipeline import DesignParameters
    from pmt_lab.design.remedies import design_with_remedies
    from pmt_lab.design.workload import check_target
    from pmt_lab.errors import BadInputError
    from pmt_lab.morph import Resolution, resolution_edges

    start = time.perf_counter()

    def progress(message: str) -> None:
        sys.stderr.write(f"design: {message}\n")

    resolution: Resolution = "coarse"
    iterations = args.max_iterations
    if args.correct:
        # checked before designing: a typo should not cost a design
        if not 0 < args.correct <= 20:
            raise BadInputError(f"--correct must be in 1..20, got {args.correct}")
        progress(
            f"--correct {args.correct} is an alias of --optimize --max-iterations "
            f"{args.correct}: the membrane-length correction loop was replaced by the "
            "adjoint optimiser"
        )
        iterations = args.correct
    optimizing = bool(args.optimize or args.correct)
    if optimizing:
        if not 0 <= iterations <= 1000:
            raise BadInputError(f"--max-iterations must be in 0..1000, got {iterations}")
        if args.max_seconds is not None and not args.max_seconds > 0:
            raise BadInputError(f"--max-seconds must be > 0, got {args.max_seconds}")
        try:
            resolution = float(args.morph_resolution)
        except ValueError:
            resolution = args.morph_resolution
        resolution_edges(resolution)

    request = TargetRequest(
        args.target,
        rings=args.rings,
        diagonal=args.diagonal,
        cells=args.cells,
        cell_size=args.cell_size,
        keep_mesh=args.keep_mesh,
        remesh=args.remesh,
    )
    target, source = prepare_target(request, progress)
    name = args.target if request.builtin else Path(args.target).stem
    check_target(target.faces)
    progress(f"target {target.name}: {len(target.faces)} faces, diagonal {target.diagonal:.1f} mm")
    ratios = _shrink_ratios(args, db, where, exists)
    progress(
        f"shrink ratios rod {ratios.rod:.4f}, membrane {ratios.membrane:.4f}, swelling "
        f"{ratios.swelling:.3f} ({ratios.source}: {ratios.note})"
    )
    material, material_note = choose_material(args, db, _sample_batch(db, sample))
    progress(f"material model: {material_note}")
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
        full_method=args.full_method,
        ratios=ratios,
        material=material,
    )
    result = design_with_remedies(target, params, progress, source)
    optimized = None
    if optimizing:
        from pmt_lab.morph.optimize import OptimizeOptions, optimize

        optimized = optimize(
            result,
            OptimizeOptions(iterations=iterations, seconds=args.max_seconds, resolution=resolution),
            progress=progress,
        )
        result = optimized.design
    out_dir = Path(args.out) if args.out else Path(f"design-{name}")
    files = write_all(result, out_dir)
    if optimized is not None:
        from pmt_lab.morph.optimize_report import write_outputs

        files.update(write_outputs(optimized, out_dir))
    store, store_note = _storing(args, exists, where)
    design_id = None
    if store and db is not None and actor is not None:
        prediction = None
        if optimized is not None and optimized.prediction.converged:
            # like pmt-lab morph: a forward model that did not converge predicts nothing
            pred = optimized.prediction
            prediction = (
                pred.mean_deviation_pct,
                {
                    "source": "design --optimize",
                    "max_deviation_pct": pred.max_deviation_pct,
                    "star_flips": pred.star_flips,
                    "stability_margin": pred.stability_margin,
                    "resolution": str(args.morph_resolution),
                    "iterations": optimized.iterations,
                    "scored": "visible side",
                },
            )
        design_id = _store(
            db, actor, result, files, sample, params.perimeter, out_dir, where, prediction
        )
        progress(
            f"stored design {design_id} in {where}"
            + ("" if sample is None else f" and attached it to sample {sample[1]}")
        )
    elif store_note:
        progress(f"not stored: {store_note}")
    seconds = time.perf_counter() - start
    w, h = result.lcd_size
    summary: dict[str, object] = {
        "target": target.name,
        "perimeter": params.perimeter,
        "perimeter_method": result.perimeter_method,
        "perimeter_fallback": result.perimeter_fallback,
        "remedies": result.remedies,
        "cells": len(result.target.faces),
        "polygon_spread_ratio": result.spread_ratio,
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
        "shrink_ratios": ratios.to_dict(),
        "material_model": {
            "source": material.source if material else "paper",
            "note": material_note,
        },
        "design_id": design_id,
        "sample": None if sample is None else sample[1],
        "stored": design_id is not None,
        "database": where if design_id is not None else None,
        "store_note": store_note,
    }
    if optimized is not None:
        summary["prediction"] = optimized.prediction.as_dict()
        summary["optimization"] = optimized.optimization_dict()
        if args.correct:
            # the old key, for callers of the alias: the iterations as the optimiser ran them
            rows = [{**row, "converged": True} for row in optimized.history]
            objectives = [row["objective"] for row in rows]
            best = objectives.index(min(objectives))
            summary["correction"] = {
                "iterations": args.correct,
                "best_iteration": best,
                "deviation_per_iteration": rows,
                "note": "alias of --optimize",
            }
    progress(f"wrote {out_dir} in {seconds:.1f} s")
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"target    {target.name} ({params.perimeter} perimeter, {params.printer})")
        if result.perimeter_fallback:
            print(f"perimeter by {result.perimeter_method}: {result.perimeter_fallback}")
        print(
            f"pattern   {w:.1f} × {h:.1f} mm on the LCD, ratio {result.pattern_ratio:.3f}, "
            f"polygon spread {result.spread_ratio:.3f} (limit 1/s "
            f"{ratios.budget_ratio:.3f})"
        )
        if result.remedies:
            print(f"remedy    {', '.join(result.remedies)}")
        print(
            f"solver    {result.solution.iterations} iterations, developability "
            f"{result.solution.developability_residual:.1e} rad"
        )
        print(f"ratios    rod {ratios.rod:.4f}, membrane {ratios.membrane:.4f} ({ratios.source})")
        for key, path in files.items():
            print(f"{key:<9} {path if path else '(not written)'}")
        if design_id is not None:
            print(f"stored    design {design_id}" + (f", sample {sample[1]}" if sample else ""))
        if optimized is not None:
            pred, start_pred = optimized.prediction, optimized.initial
            print(
                f"predicted {pred.mean_deviation_pct:.2f} % mean, {pred.max_deviation_pct:.2f} % "
                f"max (visible side; start {start_pred.mean_deviation_pct:.2f} %), "
                f"{pred.star_flips}/{pred.stars} flips, {optimized.iterations} iterations "
                f"in {optimized.seconds:.0f} s ({optimized.stopped})"
            )
    return 0
