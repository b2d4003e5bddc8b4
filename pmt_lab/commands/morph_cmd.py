"""``pmt-lab morph DESIGN_DIR``: predict the dried shape of a design and its deviation.

When a database is configured (as for ``pmt-lab design``: an existing SQLite file or a
server URL) and the folder's design.json is one it stores, the predicted mean deviation is
kept on that design (``design.predicted`` event; the TUI's Designs screen shows it),
unless ``--no-store``. A morph that did not converge is not kept: it is no prediction.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from pmt_lab.commands.common import (
    add_db_option,
    add_json_option,
    add_operator_option,
    database_exists,
    open_db_from_args,
)
from pmt_lab.commands.model_option import add_model_option, choose_material


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``morph`` command."""
    parser = subparsers.add_parser(
        "morph", help="forward model: the 3D shape a design's film takes after drying"
    )
    parser.add_argument("design_dir", help="a folder written by `pmt-lab design`")
    parser.add_argument("--out", metavar="FILE.stl", help="STL path (default: DIR/morph.stl)")
    parser.add_argument(
        "--resolution",
        default="coarse",
        help="coarse (1.6 mm edges), fine (1.0 mm) or a membrane edge length in mm",
    )
    parser.add_argument(
        "--source",
        choices=("bitmap", "crease"),
        default="bitmap",
        help="rods from the exposure PNG or from the FOLD crease pattern",
    )
    parser.add_argument(
        "--no-store",
        action="store_true",
        help="do not keep the prediction on the design's database record",
    )
    add_model_option(parser)
    add_db_option(parser)
    add_operator_option(parser)
    add_json_option(parser)
    parser.set_defaults(handler=run)


def _keep_prediction(args: argparse.Namespace, design_dir: Path, rep: Any) -> dict[str, Any]:
    """Store the predicted deviation on the design's record; say what happened."""
    from sqlalchemy.exc import SQLAlchemyError

    from pmt_lab.errors import WorkFailedError
    from pmt_lab.records import find_design_by_report, record_prediction

    if args.no_store:
        return {"prediction_stored": False, "design_id": None, "store_note": "--no-store"}
    exists, where = database_exists(args)
    note = None
    if not exists:
        note = f"no database at {where}"
    elif rep.mean_deviation_pct is None:
        note = "the design names no target to compare with"
    elif not rep.converged:
        note = "the forward model did not converge: no prediction to keep"
    if note is not None:
        return {"prediction_stored": False, "design_id": None, "store_note": note}
    db, actor = open_db_from_args(args)
    try:
        design_id = find_design_by_report(db, design_dir / "design.json")
        if design_id is None:
            note = f"its design.json matches no design stored in {where}"
            return {"prediction_stored": False, "design_id": None, "store_note": note}
        details = {
            "source": "morph",
            "max_deviation_pct": rep.max_deviation_pct,
            "resolution": str(args.resolution),
            "iterations": rep.iterations,
            "linear_solver": rep.linear_solver,
        }
        record_prediction(db, actor, design_id, float(rep.mean_deviation_pct), details)
    except (SQLAlchemyError, OSError) as exc:
        raise WorkFailedError(
            f"the morph's files were written but keeping its prediction in {where} failed "
            f"({type(exc).__name__}: {exc}); fix the database and run again, or use --no-store"
        ) from exc
    finally:
        db.dispose()
    return {"prediction_stored": True, "design_id": design_id, "store_note": None}


def run(args: argparse.Namespace) -> int:
    """Morph one design and write STL, report and deviation map."""
    from pmt_lab.errors import BadInputError
    from pmt_lab.evaluation.maps import write_outputs
    from pmt_lab.morph import Resolution, morph_design

    start = time.perf_counter()

    def progress(message: str) -> None:
        sys.stderr.write(f"morph: {message}\n")

    design_dir = Path(args.design_dir)
    resolution: Resolution
    try:
        resolution = float(args.resolution)
    except ValueError:
        resolution = args.resolution
    if isinstance(resolution, str) and resolution not in ("coarse", "fine"):
        raise BadInputError(f"--resolution: expected coarse, fine or mm, got {args.resolution!r}")
    material, material_note = choose_material(args)
    progress(
        f"material model: {material_note}"
        if material is not None
        else f"material model: the design's ({material_note})"
    )
    result = morph_design(
        design_dir,
        resolution=resolution,
        source=args.source,
        material=material,
        progress=progress,
    )
    stl = Path(args.out) if args.out else design_dir / "morph.stl"
    files: dict[str, Any] = {"stl": str(result.write_stl(stl))}
    evaluation = result.report.extra.pop("evaluation", None)
    if evaluation is not None:
        maps = write_outputs(evaluation, stl.parent, stem=f"{stl.stem}_deviation")
        files["map"] = maps["png"]
        files["map_ply"] = maps["ply"]
        files["evaluation"] = maps["json"]
    report_path = stl.with_name(f"{stl.stem}.json")
    files["report"] = str(report_path)
    rep = result.report
    summary = {
        "design": str(design_dir),
        "mean_deviation_pct": rep.mean_deviation_pct,
        "max_deviation_pct": rep.max_deviation_pct,
        "star_flips": rep.star_flips,
        "stars": rep.stars,
        "mirror_branch": rep.mirror_branch,
        "converged": rep.converged,
        "iterations": rep.iterations,
        "residual_n": rep.residual,
        "energy_nmm": rep.energy,
        "max_rod_strain": rep.max_rod_strain,
        "membrane_stretch": list(rep.membrane_stretch),
        "mesh": {
            "vertices": rep.vertices,
            "faces": rep.faces,
            "rod_faces": rep.rod_faces,
            "unrecovered_segments": rep.unrecovered_segments,
        },
        "resolution": args.resolution,
        "linear_solver": rep.linear_solver,
        "material_model": rep.material,
        "source": args.source,
        "files": files,
        "seconds": time.perf_counter() - start,
    }
    try:
        summary.update(_keep_prediction(args, design_dir, rep))
    finally:  # the report is written whether or not the database took the prediction
        report_path.write_text(
            json.dumps({**summary, "report": rep.as_dict()}, indent=2, default=str),
            encoding="utf-8",
        )
    if summary["prediction_stored"]:
        progress(f"kept the prediction on design {summary['design_id']}")
    else:
        progress(f"prediction not kept: {summary['store_note']}")
    progress(f"wrote {stl} in {summary['seconds']:.1f} s")
    if args.json:
        print(json.dumps(summary))
    else:
        mean, mx = rep.mean_deviation_pct, rep.max_deviation_pct
        if mean is not None and mx is not None:
            print(f"deviation  mean {mean:.2f} %, max {mx:.2f} % of the target diagonal")
        print(f"stars      {rep.star_flips} of {rep.stars} flipped")
        print(
            f"solver     {rep.iterations} iterations, residual {rep.residual:.2e} N, "
            f"{'converged' if rep.converged else 'NOT converged'}"
        )
        for key, path in files.items():
            print(f"{key:<10} {path}")
    return 0
