"""Accuracy of the inverse design: the forward model's visible-side deviation before and
after ``pmt_lab.morph.optimize``, per target and perimeter, with the time per design.

Each cell designs the built-in target at the paper's size (default 4 rings, ~60 mm),
predicts it from its own bitmap (visible side, after registration, as a scan would
see it), optimises the flat pattern within the budget, re-rasterises and re-meshes
the result and predicts it again from flat. Optionally the optimised design is then
morphed at other meshes and with the other seed sign (robustness).

Environment: ``PMT_BENCH_DESIGN_RINGS`` (default 4), ``PMT_BENCH_DESIGN_DIAGONAL``
(mm, default: the target's own), ``PMT_BENCH_DESIGN_TARGETS`` (default
``dome,saddle,gyroid``), ``PMT_BENCH_DESIGN_PERIMETERS`` (default
``none,partial,full``), ``PMT_BENCH_DESIGN_RESOLUTION`` (default ``1.2``),
``PMT_BENCH_DESIGN_ITERATIONS`` (default 20), ``PMT_BENCH_DESIGN_SECONDS`` (budget
per design, default 300), ``PMT_BENCH_DESIGN_CHECK_EDGES`` (meshes of the robustness
check, mm, comma list, default empty), ``PMT_BENCH_DESIGN_CHECK_SEEDS`` (1: also
morph with the seed's sign reversed). Run it with ``nice`` — a paper-size cell takes
minutes.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import cast

from pmt_lab.design.exports import write_all
from pmt_lab.design.materials import Perimeter
from pmt_lab.design.pipeline import DesignParameters, design
from pmt_lab.design.targets import builtin_target
from pmt_lab.morph import design_target, morph_design
from pmt_lab.morph.design_io import load_design
from pmt_lab.morph.optimize import OptimizeOptions, StarSides, optimize, predict

Row = tuple[str, float, str]


def _floats(name: str, default: str) -> list[float]:
    text = os.environ.get(name, default)
    return [float(v) for v in text.split(",") if v.strip()]


def _printer(tag: str) -> Callable[[str], None]:
    def say(message: str) -> None:
        print(f"  {tag}: {message}", flush=True)

    return say


def main() -> list[Row]:
    """One row block per cell: before/after mean and max %, flips, margin, seconds."""
    rings = int(os.environ.get("PMT_BENCH_DESIGN_RINGS", "4"))
    diagonal = os.environ.get("PMT_BENCH_DESIGN_DIAGONAL")
    targets = os.environ.get("PMT_BENCH_DESIGN_TARGETS", "dome,saddle,gyroid").split(",")
    perimeters = os.environ.get("PMT_BENCH_DESIGN_PERIMETERS", "none,partial,full").split(",")
    resolution = float(os.environ.get("PMT_BENCH_DESIGN_RESOLUTION", "1.2"))
    iterations = int(os.environ.get("PMT_BENCH_DESIGN_ITERATIONS", "20"))
    seconds = float(os.environ.get("PMT_BENCH_DESIGN_SECONDS", "300"))
    check_edges = _floats("PMT_BENCH_DESIGN_CHECK_EDGES", "")
    check_seeds = os.environ.get("PMT_BENCH_DESIGN_CHECK_SEEDS", "0") == "1"
    rows: list[Row] = []
    for name in targets:
        kwargs: dict[str, float] = {"rings": rings}
        if diagonal:
            kwargs["diagonal"] = float(diagonal)
        target = builtin_target(name, **kwargs)
        for perimeter in perimeters:
            tag = f"{name}/{perimeter}"
            params = DesignParameters(perimeter=cast(Perimeter, perimeter))
            began = time.perf_counter()
            start = design(target, params)
            out = optimize(
                start,
                OptimizeOptions(iterations=iterations, seconds=seconds, resolution=resolution),
                progress=_printer(tag),
            )
            wall = time.perf_counter() - began
            before, after, loop = out.initial, out.prediction, out.loop_prediction
            rows += [
                (f"{tag} before: mean % (visible side)", before.mean_deviation_pct, "%"),
                (f"{tag} before: max %", before.max_deviation_pct, "%"),
                (f"{tag} before: star flips", float(before.star_flips), f"of {before.stars}"),
                (f"{tag} after: mean % (re-meshed from bitmap)", after.mean_deviation_pct, "%"),
                (f"{tag} after: max %", after.max_deviation_pct, "%"),
                (f"{tag} after: star flips", float(after.star_flips), f"of {after.stars}"),
                (
                    f"{tag} after: stability margin",
                    float(after.stability_margin or 0.0),
                    "N/mm",
                ),
                (
                    f"{tag} loop (fixed mesh): mean %",
                    float("nan") if loop is None else loop.mean_deviation_pct,
                    "%",
                ),
                (f"{tag} iterations", float(out.iterations), out.stopped),
                (f"{tag} time per design", wall, "s"),
            ]
            if check_edges or check_seeds:
                rows += _robustness(out.design, tag, resolution, check_edges, check_seeds)
    return rows


def _robustness(
    optimised: object, tag: str, resolution: float, edges: list[float], seeds: bool
) -> list[Row]:
    """The optimised design re-morphed from flat at other meshes and seed signs."""
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "optimised"
        write_all(optimised, folder)  # type: ignore[arg-type]
        info = load_design(folder)
        target = design_target(info.report)
        cases = [(edge, 1.0) for edge in edges]
        if seeds:
            cases += [(resolution, -1.0)] + [(edge, -1.0) for edge in edges]
        for edge, sign in cases:
            result = morph_design(folder, resolution=edge, seed_sign=sign)
            sides = StarSides(info, result.flat)
            pred, _ = predict(result, target, sides, edge)
            label = f"{tag} check mesh {edge:g} mm seed {sign:+.0f}"
            rows += [
                (f"{label}: mean %", pred.mean_deviation_pct, "%"),
                (f"{label}: flips", float(pred.star_flips), pred.branch),
            ]
    return rows
