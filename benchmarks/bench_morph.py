"""Forward-model accuracy table and mesh convergence (``benchmarks/run.py morph``).

For dome, saddle and gyroid × perimeter none / partial / full: design the target, morph
its exposure bitmap, and print the predicted mean and max deviation (% of the target's
bounding-box diagonal, the evaluation module's metric), star flips, Newton iterations,
convergence (both tolerances met), the final residual, and wall and CPU time. Then a
mesh convergence study on the first cell (or those named): the same design at decreasing
edge lengths (rod edge 0.7 × membrane edge), and the rod edge alone refined at a fixed
membrane edge.
The load average is printed first: the machine is shared, so wall times are noisy and
CPU times are the better figure.

Environment: ``PMT_BENCH_MORPH_RINGS`` (target cell rings, default 2; the paper-size
default is 4), ``PMT_BENCH_MORPH_RESOLUTION`` (default ``1.2``: membrane edge 1.2 mm,
rod edge 0.84 mm, the mesh the convergence study finds converged; ``coarse`` is
1.6/1.0 mm),
``PMT_BENCH_MORPH_TARGETS`` / ``..._PERIMETERS`` (comma lists),
``PMT_BENCH_MORPH_EDGES`` (convergence membrane edges, mm, default ``2.2,1.6,1.2,1.0,0.85``;
empty: no study), ``PMT_BENCH_MORPH_ROD_EDGES`` (rod edges at the membrane edge
``PMT_BENCH_MORPH_ROD_STUDY_EDGE``, default ``1.12,0.7,0.5`` at 1.6 mm; empty: none),
``PMT_BENCH_MORPH_STUDY_CELLS`` (cells the studies run on, e.g.
``dome-none,saddle-none``; default: the first cell of the table),
``PMT_BENCH_MORPH_LINEAR_SOLVER`` (``auto``, ``cholmod`` or ``superlu``; the one used is
printed).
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
from pmt_lab.morph import MorphReport, Resolution, SolverOptions, morph_design
from pmt_lab.morph.linear import backend_name

Row = tuple[str, float, str]
#: Further Newton steps after convergence whose largest vertex move each cell reports.
CHECK_STEPS = 20
LINEAR_SOLVER = os.environ.get("PMT_BENCH_MORPH_LINEAR_SOLVER", "auto")


def _resolution(text: str) -> Resolution:
    try:
        return float(text)
    except ValueError:
        return cast(Resolution, text)


def _floats(name: str, default: str) -> list[float]:
    text = os.environ.get(name, default).strip()
    return [float(v) for v in text.split(",")] if text else []


def _design_dir(root: Path, name: str, perimeter: str, rings: int) -> Path:
    out = root / f"{name}-{perimeter}"
    target = builtin_target(name, rings=rings)
    params = DesignParameters(perimeter=cast(Perimeter, perimeter))
    write_all(design(target, params), out)
    return out


def _morph(
    folder: Path, resolution: Resolution, check: int = 0
) -> tuple[MorphReport, float, float]:
    """Report, wall seconds, CPU seconds (this process, all threads), both without the
    ``check`` further Newton steps after convergence."""
    wall, cpu = time.perf_counter(), time.process_time()
    options = SolverOptions(check_steps=check, linear_solver=LINEAR_SOLVER)
    report = morph_design(folder, resolution=resolution, options=options).report
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    check_wall, check_cpu = report.extra.get("check_seconds", (0.0, 0.0))
    return report, wall - check_wall, cpu - check_cpu


def _study(cell: Path, tag: str, resolutions: list[tuple[float, float]]) -> list[Row]:
    rows: list[Row] = []
    previous = None
    for edge, rod_edge in resolutions:
        rep, wall, cpu = _morph(cell, (edge, rod_edge))
        mean = rep.mean_deviation_pct or 0.0
        label = f"{tag} {cell.name} edge {edge:g}/{rod_edge:g} mm"
        rows += [
            (f"{label} triangles", rep.faces, ""),
            (f"{label} mean deviation", mean, "%"),
            (f"{label} max deviation", rep.max_deviation_pct or 0.0, "%"),
            (f"{label} energy", rep.energy, "N·mm"),
            (f"{label} converged", float(rep.converged), ""),
            (f"{label} time", wall, "s"),
            (f"{label} CPU time", cpu, "s"),
        ]
        if previous is not None:
            rows.append((f"{label} change from previous", mean - previous, "%"))
        previous = mean
        print(
            f"{label}: {rep.faces} triangles, mean {mean:.3f} %, E {rep.energy:.5g} N·mm, "
            f"{'converged' if rep.converged else 'NOT converged'}, {wall:.0f} s "
            f"({cpu:.0f} s CPU)",
            file=sys.stderr,
        )
    return rows


def main() -> list[Row]:
    """Accuracy table rows, then mesh-convergence rows."""
    rings = int(os.environ.get("PMT_BENCH_MORPH_RINGS", "2"))
    resolution = _resolution(os.environ.get("PMT_BENCH_MORPH_RESOLUTION", "1.2"))
    targets = os.environ.get("PMT_BENCH_MORPH_TARGETS", "dome,saddle,gyroid").split(",")
    perimeters = os.environ.get("PMT_BENCH_MORPH_PERIMETERS", "none,partial,full").split(",")
    edges = _floats("PMT_BENCH_MORPH_EDGES", "2.2,1.6,1.2,1.0,0.85")
    rod_edges = _floats("PMT_BENCH_MORPH_ROD_EDGES", "1.12,0.7,0.5")
    rod_study_edge = float(os.environ.get("PMT_BENCH_MORPH_ROD_STUDY_EDGE", "1.6"))
    study_cells = [c for c in os.environ.get("PMT_BENCH_MORPH_STUDY_CELLS", "").split(",") if c]
    load = os.getloadavg()
    rows: list[Row] = [("load average (1 min) at start", load[0], "")]
    backend = backend_name(LINEAR_SOLVER)
    print(
        f"load average {load[0]:.1f} on {os.cpu_count()} cores; factorisation: {backend}",
        file=sys.stderr,
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        folders: list[Path] = []
        for name in targets:
            for perimeter in perimeters:
                tag = f"{name} ({perimeter})"
                try:
                    folder = _design_dir(root, name, perimeter, rings)
                except PmtLabError as exc:
                    print(f"{tag}: design failed: {exc}", file=sys.stderr)
                    continue
                folders.append(folder)
                rep, wall, cpu = _morph(folder, resolution, CHECK_STEPS)
                moved = rep.check_move_mm if rep.check_move_mm is not None else -1.0
                mean = rep.mean_deviation_pct if rep.mean_deviation_pct is not None else -1.0
                mx = rep.max_deviation_pct if rep.max_deviation_pct is not None else -1.0
                rows += [
                    (f"{tag} mean deviation", mean, "%"),
                    (f"{tag} max deviation", mx, "%"),
                    (f"{tag} star flips (of {rep.stars})", rep.star_flips, ""),
                    (f"{tag} Newton iterations", rep.iterations, ""),
                    (f"{tag} converged", float(rep.converged), ""),
                    (f"{tag} residual", rep.residual, "N"),
                    (f"{tag} move over {CHECK_STEPS} more Newton steps", moved, "mm"),
                    (f"{tag} triangles", rep.faces, ""),
                    (f"{tag} time", wall, "s"),
                    (f"{tag} CPU time", cpu, "s"),
                ]
                print(
                    f"{tag}: mean {mean:.2f} %, max {mx:.2f} %, flips {rep.star_flips}/"
                    f"{rep.stars}, {rep.iterations} it, "
                    f"{'converged' if rep.converged else 'NOT converged'} "
                    f"(residual {rep.residual:.1e} N, {CHECK_STEPS} more steps move "
                    f"{moved:.1e} mm), {rep.faces} triangles, {wall:.0f} s ({cpu:.0f} s CPU)",
                    file=sys.stderr,
                )
        studied = [f for f in folders if f.name in study_cells] if study_cells else folders[:1]
        for folder in studied:
            rows += _study(folder, "convergence", [(e, 0.7 * e) for e in edges])
            rows += _study(folder, "rod edge", [(rod_study_edge, r) for r in rod_edges])
    return rows
