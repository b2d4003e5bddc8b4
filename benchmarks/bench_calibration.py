"""Coupon calibration on the simulated bench (``benchmarks/run.py calibration``).

1. **Coverage.** For ``PMT_BENCH_CAL_SEEDS`` specimens (default 10), the bench's film
   (hidden parameters, :func:`pmt_lab.simulators.film.bench_material`) dries the twin
   test's coupons (strip-3 and disk), the simulated scanner scans them, and the fit
   recovers membrane relaxation and rod rest curvature from the paper's defaults. Prints
   each fit's error in its own standard deviations and the fraction inside ±2σ.
2. **Prediction of a design.** One specimen's coupons (all five) are fitted; then the
   dry run's paper-size dome design is morphed by the bench's film (its "scan": the
   true dried shape) and predicted with the paper's model and with the calibrated one;
   prints each prediction's mean distance from the bench's shape (after registration)
   and from the target. ``PMT_BENCH_CAL_DESIGN=0`` skips it.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from pmt_lab.design.coupons import coupon_plate
from pmt_lab.morph.calibrate import CouponShape, fit_material
from pmt_lab.printers import get_profile
from pmt_lab.simulators.film import bench_material, dried_coupons, scan_coupon

Row = tuple[str, float, str]
TWIN = ("strip-3", "disk")


def _say(message: str) -> None:
    sys.stderr.write(f"calibration: {message}\n")


def _coupons(plate: Any, profile: Any, names: tuple[str, ...]) -> list[CouponShape]:
    out = []
    for name in names:
        image, outline = plate.coupon(name).crop(plate.design, profile)
        out.append(CouponShape.from_bitmap(name, image, profile.pixel_pitch_x, outline))
    return out


def _fit(seed: int, names: tuple[str, ...]) -> tuple[Any, Any]:
    profile = get_profile("photon-mono-2")
    plate = coupon_plate(profile)
    truth = bench_material(seed)
    dried = dried_coupons(plate.design, profile, truth, names)
    rng = np.random.default_rng(seed)
    scans = {}
    for k, (name, (v, f)) in enumerate(sorted(dried.items())):
        a = rng.uniform(0, 2 * np.pi)
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        scans[name] = scan_coupon(v, f, seed=100 * seed + k) @ rot.T + rng.normal(0, 5, 3)
    return truth, fit_material(_coupons(plate, profile, names), scans)


def main() -> list[Row]:
    rows: list[Row] = []
    seeds = int(os.environ.get("PMT_BENCH_CAL_SEEDS", "10"))
    inside = {"membrane_relaxation": 0, "rod_rest_curvature": 0}
    for seed in range(seeds):
        start = time.perf_counter()
        truth, fit = _fit(seed, TWIN)
        for name, p in fit.parameters.items():
            z = (p["value"] - getattr(truth, name)) / p["sd"]
            inside[name] += int(abs(z) <= 2.0)
            rows.append((f"seed {seed} {name} error / sd", float(z), "sd"))
            _say(
                f"seed {seed} {name}: {p['value']:.5g} ± {p['sd']:.2g}, "
                f"true {getattr(truth, name):.5g}"
            )
        rows.append((f"seed {seed} fit time", time.perf_counter() - start, "s"))
    for name, n in inside.items():
        rows.append((f"{name}: true value inside ±2 sd", 100.0 * n / max(seeds, 1), "%"))
    if os.environ.get("PMT_BENCH_CAL_DESIGN", "1") != "0":
        rows += _design_rows()
    return rows


def _design_rows() -> list[Row]:
    """Paper vs calibrated prediction of the dry run's dome against the bench's film."""
    from pmt_lab.design.exports import write_all
    from pmt_lab.design.pipeline import DesignParameters, design
    from pmt_lab.design.targets import builtin_target
    from pmt_lab.evaluation import evaluate
    from pmt_lab.morph import MaterialModel, morph_design

    seed = 1
    truth, fit = _fit(seed, ("strip-1", "strip-2", "strip-3", "disk", "star"))
    calibrated = fit.material
    rows: list[Row] = [
        (f"design specimen {name} fitted", float(p["value"]), p["unit"])
        for name, p in fit.parameters.items()
    ]
    rows += [(f"design specimen {n} true", float(getattr(truth, n)), "") for n in fit.parameters]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "dome"
        write_all(design(builtin_target("dome"), DesignParameters()), folder)
        bench = morph_design(folder, resolution=2.2, material=truth, evaluate=False)
        for label, material in (("paper", MaterialModel()), ("calibrated", calibrated)):
            pred = morph_design(folder, resolution=2.2, material=material)
            ev = evaluate(bench.trimesh(), pred.trimesh(), allow_mismatch=True)
            rows.append(
                (f"dome: {label} prediction vs bench film, mean", float(ev.stats.mean_mm), "mm")
            )
            rows.append(
                (
                    f"dome: {label} prediction vs target, mean",
                    float(pred.report.mean_deviation_pct or np.nan),
                    "%",
                )
            )
    return rows
