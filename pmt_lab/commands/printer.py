"""``pmt-lab printer calibration-pattern [--printer PROFILE] --out DIR``.

Writes the asymmetric ruler-and-glyph bitmap (1-bit PNG at the LCD's DPI, as seen from above
the LCD), the job file in the printer's native format (profile orientation applied), and the
technician's instructions with the exact lengths to measure.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from pmt_lab.commands.common import add_json_option, load_from_args
from pmt_lab.errors import BadInputError, WorkFailedError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``printer calibration-pattern``."""
    parser = subparsers.add_parser("printer", help="printer jobs and calibration")
    sub = parser.add_subparsers(dest="printer_command", metavar="ACTION", required=True)
    cal = sub.add_parser(
        "calibration-pattern", help="write a ruler + glyph job to check pitch and mirroring"
    )
    cal.add_argument("--printer", metavar="PROFILE", help="printer profile (default: config)")
    cal.add_argument("--out", metavar="DIR", required=True, help="folder for PNG, job and notes")
    cal.add_argument(
        "--exposure", type=float, default=85.0, metavar="S", help="exposure in s (default 85)"
    )
    cal.add_argument(
        "--format", choices=["native", "sl1"], default="native", help="job file format"
    )
    add_json_option(cal)
    cal.set_defaults(handler=run_calibration)
    plate = sub.add_parser(
        "coupon-plate",
        help="write the coupon plate job: the test patterns `pmt-lab calibrate model` fits",
    )
    plate.add_argument("--printer", metavar="PROFILE", help="printer profile (default: config)")
    plate.add_argument("--out", metavar="DIR", required=True, help="folder for PNG, job and notes")
    plate.add_argument(
        "--exposure", type=float, default=85.0, metavar="S", help="exposure in s (default 85)"
    )
    plate.add_argument(
        "--format", choices=["native", "sl1"], default="native", help="job file format"
    )
    add_json_option(plate)
    plate.set_defaults(handler=run_coupon_plate)


def run_calibration(args: argparse.Namespace) -> int:
    """Write the calibration pattern files."""
    from pmt_lab.drivers.printer.calibration import calibration_pattern
    from pmt_lab.drivers.printer.job import build_job, check_exposure
    from pmt_lab.printers import get_profile, pitch_note

    key = args.printer or load_from_args(args).settings.printer.profile
    profile = get_profile(key)
    check_exposure(profile, args.exposure)  # before anything is written
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInputError(f"--out {out}: cannot create folder ({exc.strerror})") from None
    size = f"{profile.resolution_x} × {profile.resolution_y}"
    sys.stderr.write(f"pmt-lab: rasterising on {size} px\n")
    pattern = calibration_pattern(profile)
    stem = f"calibration-{profile.key}"
    fmt = "sl1" if args.format == "sl1" else None
    job = build_job(profile, pattern.design, args.exposure, stem, file_format=fmt)
    png = out / f"{stem}.png"
    job_path = out / job.filename
    notes = out / f"{stem}.txt"
    dpi = (25.4 / profile.pixel_pitch_x, 25.4 / profile.pixel_pitch_y)
    try:
        Image.fromarray(np.asarray(pattern.design, dtype=bool)).save(png, dpi=dpi)
        job_path.write_bytes(job.data)
        notes.write_text(
            pattern.instructions(profile) + "\n" + pitch_note(profile) + "\n", encoding="utf-8"
        )
    except OSError as exc:
        raise WorkFailedError(f"cannot write into {out}: {exc.strerror}") from None
    result = {
        "printer": profile.key,
        "pixel_pitch_mm": [round(profile.pixel_pitch_x, 6), round(profile.pixel_pitch_y, 6)],
        "transform": profile.transform,
        "transform_verified": profile.transform_verified,
        "ruler_x_mm": round(pattern.ruler_x, 4),
        "ruler_y_mm": round(pattern.ruler_y, 4),
        "glyph_height_mm": round(pattern.glyph_height, 4),
        "exposure_s": args.exposure,
        "job_sha256": job.sha256,
        "files": {"png": str(png), "job": str(job_path), "instructions": str(notes)},
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(pitch_note(profile))
    print(f"wrote {png}, {job_path} and {notes}")
    print(
        f"measure: X ruler {pattern.ruler_x:.3f} mm, Y ruler {pattern.ruler_y:.3f} mm; the F "
        "must read normally from above"
    )
    return 0


def run_coupon_plate(args: argparse.Namespace) -> int:
    """Write the coupon plate: PNG, job, instructions and the coupons' layout (JSON)."""
    from pmt_lab.design.coupons import coupon_plate
    from pmt_lab.drivers.printer.job import build_job, check_exposure
    from pmt_lab.printers import get_profile

    key = args.printer or load_from_args(args).settings.printer.profile
    profile = get_profile(key)
    check_exposure(profile, args.exposure)  # before anything is written
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInputError(f"--out {out}: cannot create folder ({exc.strerror})") from None
    plate = coupon_plate(profile)
    stem = f"coupon-plate-{profile.key}"
    fmt = "sl1" if args.format == "sl1" else None
    job = build_job(profile, plate.design, args.exposure, stem, file_format=fmt)
    png, job_path = out / f"{stem}.png", out / job.filename
    notes, layout = out / f"{stem}.txt", out / f"{stem}.json"
    dpi = (25.4 / profile.pixel_pitch_x, 25.4 / profile.pixel_pitch_y)
    coupons = [c.to_dict() for c in plate.coupons]
    try:
        Image.fromarray(np.asarray(plate.design, dtype=bool)).save(png, dpi=dpi)
        job_path.write_bytes(job.data)
        notes.write_text(plate.instructions(profile), encoding="utf-8")
        layout.write_text(
            json.dumps({"printer": profile.key, "coupons": coupons}, indent=2), encoding="utf-8"
        )
    except OSError as exc:
        raise WorkFailedError(f"cannot write into {out}: {exc.strerror}") from None
    result = {
        "printer": profile.key,
        "coupons": coupons,
        "exposure_s": args.exposure,
        "job_sha256": job.sha256,
        "files": {
            "png": str(png),
            "job": str(job_path),
            "instructions": str(notes),
            "layout": str(layout),
        },
    }
    if args.json:
        print(json.dumps(result))
        return 0
    sys.stdout.write(plate.instructions(profile))
    print(f"wrote {png}, {job_path}, {notes} and {layout}")
    return 0
