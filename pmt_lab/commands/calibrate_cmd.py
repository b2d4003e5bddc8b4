"""``pmt-lab calibrate model``: fit the forward model to scanned coupons."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pmt_lab.commands.common import (
    add_db_option,
    add_json_option,
    add_operator_option,
    load_from_args,
    open_db_from_args,
)
from pmt_lab.errors import BadInputError

if TYPE_CHECKING:
    from pmt_lab.morph.calibrate import CalibrationFit

DESCRIPTION = """\
Fit the forward model's uncertain parameters to scanned coupons and store the calibration
for the samples' batch; `pmt-lab design` and `pmt-lab morph` then use the newest
calibration (unless --model paper).

The coupon plate (`pmt-lab printer coupon-plate --out DIR`) is one printer job with five
labelled coupons: three 12 x 4 mm membrane strips with one straight rod of 8, 15 and 22
pixels (strip-1..3: their curl measures the rods' rest curvature against the membrane's
pull), a 16 mm disk with six radial rods (disk: an e-cone, the membrane's tension against
the rods) and a hexagon with six joined spokes (star: a single star tuck). Take a film
through the usual steps (swell, expose the plate's job, wash), cut the coupons out along
the outlines the plate's notes list, dry, post-cure and scan each from above (the side
away from the LCD toward the scanner); give each scan with --scan COUPON=FILE: it is
kept with the sample once the fit has accepted it, and later calibrations of the sample
read it from the database.

Fitted: membrane_relaxation (the membrane's prestress kept after drying, i.e. its pull
against the rods' stiffness) and rod_rest_curvature (1/mm, the through-thickness bias).
Everything else keeps the paper's values (moduli, thickness, rod width factor) or the
batch's Table 2 ratios. Writes one plot per coupon (scan against fitted prediction).
"""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``calibrate model``."""
    parser = subparsers.add_parser("calibrate", help="calibrate the forward model from coupons")
    sub = parser.add_subparsers(dest="calibrate_command", metavar="ACTION", required=True)
    model = sub.add_parser(
        "model",
        help="fit the forward model to the scanned coupons of the coupon plate",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    model.add_argument(
        "--sample",
        metavar="ID",
        action="append",
        required=True,
        help="coupon sample (label or id); repeat for several samples of one batch",
    )
    model.add_argument(
        "--scan",
        metavar="COUPON=FILE",
        action="append",
        default=[],
        help="a coupon's scan (STL/PLY/OBJ) to keep with the (single) sample and use",
    )
    model.add_argument(
        "--coupons",
        metavar="NAMES",
        help="comma-separated coupons to fit (default: every coupon of the plate)",
    )
    model.add_argument("--printer", metavar="PROFILE", help="printer profile (default: config)")
    model.add_argument("--out", metavar="DIR", help="folder for the plots (default ./calibration)")
    add_db_option(model)
    add_operator_option(model)
    add_json_option(model)
    model.set_defaults(handler=run_model)


def _scan_arguments(values: list[str]) -> dict[str, Path]:
    from pmt_lab.design.coupons import COUPON_NAMES

    out = {}
    for value in values:
        coupon, sep, file = value.partition("=")
        if not sep or not file:
            raise BadInputError(f"--scan {value!r}: expected COUPON=FILE")
        if coupon not in COUPON_NAMES:
            raise BadInputError(
                f"--scan {value!r}: unknown coupon {coupon!r} (coupons: {', '.join(COUPON_NAMES)})"
            )
        if not Path(file).is_file():
            raise BadInputError(f"--scan {value!r}: coupon {coupon}: no file {file}")
        out[coupon] = Path(file)
    return out


def _points(coupon: str, data: bytes, name: str) -> Any:
    import io

    import numpy as np
    import trimesh

    suffix = Path(name).suffix.lower().lstrip(".") or "stl"
    try:
        mesh: Any = trimesh.load(io.BytesIO(data), file_type=suffix, force="mesh")
        points = np.asarray(mesh.vertices, dtype=np.float64)
    except Exception as exc:  # trimesh raises many types on a corrupt file
        raise BadInputError(f"coupon {coupon}: unreadable scan mesh {name}: {exc}") from None
    if points.ndim != 2 or len(points) < 50:
        raise BadInputError(f"coupon {coupon}: the scan {name} has fewer than 50 vertices")
    return points


def run_model(args: argparse.Namespace) -> int:
    """Fit, store, plot, report."""
    from pmt_lab.design.coupons import COUPON_NAMES, coupon_plate
    from pmt_lab.morph.calibrate import CouponShape, fit_material
    from pmt_lab.morph.material import MaterialModel
    from pmt_lab.printers import get_profile
    from pmt_lab.records import resolve_sample
    from pmt_lab.reports.model_calibration import (
        coupon_scans,
        store_calibration,
        store_coupon_scan,
    )

    start = time.perf_counter()

    def progress(message: str) -> None:
        sys.stderr.write(f"calibrate: {message}\n")

    new_scans = _scan_arguments(args.scan)
    if new_scans and len(args.sample) != 1:
        raise BadInputError("--scan needs exactly one --sample (the coupons' sample)")
    names = COUPON_NAMES if args.coupons is None else tuple(args.coupons.split(","))
    for n in names:
        if n not in COUPON_NAMES:
            raise BadInputError(
                f"--coupons: unknown coupon {n!r} (coupons: {', '.join(COUPON_NAMES)})"
            )
    profile = get_profile(args.printer or load_from_args(args).settings.printer.profile)
    db, actor = open_db_from_args(args)
    try:
        with db.read() as session:
            samples = [resolve_sample(session, ref) for ref in args.sample]
            ids = [(s.id, s.label) for s in samples]
        scans: dict[str, Any] = {}
        sources: dict[str, str] = {}
        batch_id: int | None = None
        try:
            stored, batch_id = coupon_scans(db, [i for i, _ in ids])
        except BadInputError:
            if not new_scans:
                raise
            stored = []
            with db.read() as session:
                batch_id = resolve_sample(session, args.sample[0]).batch_id
        for record in stored:
            if record.coupon in names:
                scans[record.coupon] = _points(record.coupon, record.data, record.name)
                sources[record.coupon] = f"sample {record.sample}, scan {record.scan_id}"
        for coupon, path in new_scans.items():
            scans[coupon] = _points(coupon, path.read_bytes(), path.name)
            sources[coupon] = str(path)
        missing = [n for n in names if n not in scans]
        if missing:
            raise BadInputError(
                f"coupon {missing[0]}: no scan for sample(s) "
                f"{', '.join(label for _, label in ids)}"
                + (f" (also missing: {', '.join(missing[1:])})" if len(missing) > 1 else "")
                + "; give it with --scan COUPON=FILE or fit fewer with --coupons"
            )
        plate = coupon_plate(profile)
        coupons = []
        for n in names:
            image, outline = plate.coupon(n).crop(plate.design, profile)
            coupons.append(CouponShape.from_bitmap(n, image, profile.pixel_pitch_x, outline))
        progress(f"fitting {len(coupons)} coupons ({', '.join(names)}) on {profile.key}")
        fit = fit_material(coupons, scans, MaterialModel(), progress=progress)
        # only now, with a fit that matched every coupon, is anything stored
        for coupon, path in new_scans.items():
            store_coupon_scan(db, actor, samples[0], coupon, path)
        assert batch_id is not None
        calibration_id = store_calibration(
            db, actor, fit, batch_id, ids, {"printer": profile.key, "sources": sources}
        )
    finally:
        db.dispose()
    out = Path(args.out) if args.out else Path("calibration")
    plots = write_plots(fit, out, calibration_id)
    result = {
        "calibration_id": calibration_id,
        "parameters": fit.parameters,
        "residuals": [
            {
                "coupon": r.coupon,
                "mean_deviation_mm": r.mean_deviation_mm,
                "start_mean_deviation_mm": r.paper_mean_deviation_mm,
                "points": r.points,
            }
            for r in fit.residuals
        ],
        "samples": [label for _, label in ids],
        "sigma_mm": fit.sigma_mm,
        "iterations": fit.iterations,
        "material_model": {**fit.material.record(), "source": f"calibration {calibration_id}"},
        "files": {"plots": plots},
        "seconds": time.perf_counter() - start,
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"calibration {calibration_id} (samples {', '.join(label for _, label in ids)})")
    for name, p in fit.parameters.items():
        print(f"  {name:<22} {p['value']:.5g} ± {p['sd']:.2g} {p['unit']}")
    for r in fit.residuals:
        print(
            f"  {r.coupon:<8} mean deviation {r.mean_deviation_mm:.3f} mm "
            f"(paper model {r.paper_mean_deviation_mm:.3f} mm)"
        )
    print(f"plots in {out}")
    return 0


def write_plots(fit: CalibrationFit, out: Path, calibration_id: int) -> list[str]:
    """One PNG per coupon: the placed scan against the fitted prediction, from the side
    and from above (scan points coloured by their distance from the prediction)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from pmt_lab.errors import WorkFailedError
    from pmt_lab.morph.calibrate import signed_distance

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WorkFailedError(f"cannot create {out}: {exc.strerror}") from None
    files = []
    for name, (x, faces, scan) in fit.shapes.items():
        r, _ = signed_distance(scan, x, faces)
        fig, (side, top) = plt.subplots(1, 2, figsize=(10, 4))
        side.scatter(scan[:, 0], scan[:, 2], s=1, c="tab:blue", label="scan")
        side.scatter(x[:, 0], x[:, 2], s=4, c="tab:red", label="fitted prediction")
        side.set_xlabel("x, mm")
        side.set_ylabel("z, mm")
        side.set_title(f"{name}: side view")
        side.legend(loc="best", fontsize=8)
        side.set_aspect("equal", adjustable="datalim")
        im = top.scatter(scan[:, 0], scan[:, 1], s=1, c=r, cmap="coolwarm", vmin=-0.2, vmax=0.2)
        top.set_aspect("equal")
        top.set_xlabel("x, mm")
        top.set_ylabel("y, mm")
        top.set_title(f"scan − prediction, mean |d| {np.mean(np.abs(r)):.3f} mm")
        fig.colorbar(im, ax=top, label="signed distance, mm")
        fig.tight_layout()
        path = out / f"calibration-{calibration_id}-{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        files.append(str(path))
    return files
