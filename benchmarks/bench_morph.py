"""Forward-model accuracy table and mesh convergence (``benchmarks/run.py morph``).

For dome, saddle and gyroid × perimeter none / partial / full: design the target, morph
its exposure bitmap, and print the predicted mean and max deviation (% of the target's
bounding-box diagonal, the evaluation module's metric), star flips, Newton iterations,
convergence and time. Then a mesh convergence study on the first cell: the same design
at decreasing edge lengths.

Environment: ``PMT_BENCH_MORPH_RINGS`` (target cell rings, default 2 — the paper-size
default of 4 takes ~6 min per cell here), ``PMT_BENCH_MORPH_RESOLUTION`` (default
``coarse``), ``PMT_BENCH_MORPH_TARGETS`` / ``..._PERIMETERS`` (comma lists),
``PMT_BENCH_MORPH_EDGES`` (convergence edge lengths, mm, default ``2.2,1.6,1.2``).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path
from typing import cast

from pmt_lab.design.exports import write_all
from pmt_lab.design.materials import Perimeter
from pmt_lab.design.pipeline import DesignParameters, design
from pmt_lab.design.targets import builtin_target
from pmt_lab.errors import PmtLabError
from pmt_lab.morph import Resolution, morph_design


def _resolution(text: str) -> Resolution:
    try:
        return float(text)
    except ValueError:
        return cast(Resolution, text)


def _design_dir(root: Path, name: str, perimeter: str, rings: int) -> Path:
    out = root / f"{name}-{perimeter}"
    target = builtin_target(name, rings=rings)
    params = DesignParameters(perimeter=cast(Perimeter, perimeter))
    write_all(design(target, params), out)
    return out


def main() -> list[tuple[str, float, str]]:
    """Accuracy table rows, then mesh-convergence rows."""
    rings = int(os.environ.get("PMT_BENCH_MORPH_RINGS", "2"))
    resolution = _resolution(os.environ.get("PMT_BENCH_MORPH_RESOLUTION", "coarse"))
    targets = os.environ.get("PMT_BENCH_MORPH_TARGETS", "dome,saddle,gyroid").split(",")
    perimeters = os.environ.get("PMT_BENCH_MORPH_PERIMETERS", "none,partial,full").split(",")
    edges = [float(e) for e in os.environ.get("PMT_BENCH_MORPH_EDGES", "2.2,1.6,1.2").split(",")]
    rows: list[tuple[str, float, str]] = []
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        first: Path | None = None
        for name in targets:
            for perimeter in perimeters:
                tag = f"{name} ({perimeter})"
                try:
                    folder = _design_dir(root, name, perimeter, rings)
                except PmtLabError as exc:
                    print(f"{tag}: design failed: {exc}", file=sys.stderr)
                    continue
                first = first or folder
                start = time.perf_counter()
                result = morph_design(folder, resolution=resolution)
                seconds = time.perf_counter() - start
                rep = result.report
                mean = rep.mean_deviation_pct if rep.mean_deviation_pct is not None else -1.0
                mx = rep.max_deviation_pct if rep.max_deviation_pct is not None else -1.0
                rows += [
                    (f"{tag} mean deviation", mean, "%"),
                    (f"{tag} max deviation", mx, "%"),
                    (f"{tag} star flips (of {rep.stars})", rep.star_flips, ""),
                    (f"{tag} Newton iterations", rep.iterations, ""),
                    (f"{tag} converged", float(rep.converged), ""),
                    (f"{tag} triangles", rep.faces, ""),
                    (f"{tag} time", seconds, "s"),
                ]
                table.append((tag, mean, mx, rep.star_flips, rep.stars, rep.iterations, seconds))
                print(
                    f"{tag}: mean {mean:.2f} %, max {mx:.2f} %, flips {rep.star_flips}/"
                    f"{rep.stars}, {rep.iterations} it, {seconds:.0f} s",
                    file=sys.stderr,
                )
        if first is not None:
            previous = None
            for edge in edges:
                start = time.perf_counter()
                rep = morph_design(first, resolution=edge).report
                seconds = time.perf_counter() - start
                mean = rep.mean_deviation_pct or 0.0
                tag = f"convergence {first.name} edge {edge:g} mm"
                rows += [
                    (f"{tag} triangles", rep.faces, ""),
                    (f"{tag} mean deviation", mean, "%"),
                    (f"{tag} time", seconds, "s"),
                ]
                if previous is not None:
                    rows.append((f"{tag} change from previous", mean - previous, "%"))
                previous = mean
                print(
                    f"{tag}: {rep.faces} triangles, mean {mean:.3f} %, {seconds:.0f} s",
                    file=sys.stderr,
                )
    return rows
