"""Cost of one Newton step of the forward morph model (``benchmarks/run.py morph_step``).

On the 2-ring dome (perimeter none) at the accuracy table's mesh (membrane edge 1.2 mm,
rod edge 0.84 mm), at its dried equilibrium (solved first; that solve's time and Newton
steps are printed too): the element derivatives with Hessians (stretching, hinges,
angle defects, rod fibres), the energy alone (one line-search trial), the Hessian
assembly, setting up the Newton systems (ordering or symbolic analysis, once per
solve), a factorisation and a solve. Medians of
``PMT_BENCH_STEP_REPEATS`` (default 15) calls, milliseconds.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pmt_lab.design.exports import write_all
from pmt_lab.design.pipeline import DesignParameters, design
from pmt_lab.design.targets import builtin_target
from pmt_lab.morph import FilmMaterials, morph_design
from pmt_lab.morph.linear import SymmetricSystem
from pmt_lab.morph.mesh import FilmMesh
from pmt_lab.morph.solver import FilmModel, gauge_dofs

Row = tuple[str, float, str]


def _median_ms(call: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


def main() -> list[Row]:
    """Per-step timings, ms."""
    repeats = int(os.environ.get("PMT_BENCH_STEP_REPEATS", "15"))
    load = os.getloadavg()[0]
    print(f"load average {load:.1f} on {os.cpu_count()} cores", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "dome-none"
        write_all(design(builtin_target("dome", rings=2), DesignParameters()), folder)
        start = time.perf_counter()
        result = morph_design(folder, resolution=(1.2, 0.84), evaluate=False)
        solve_seconds = time.perf_counter() - start
        materials = FilmMaterials(
            rod_ratio=result.report.rod_ratio, membrane_ratio=result.report.membrane_ratio
        )
    model = FilmModel(FilmMesh(result.flat, result.faces, result.rod), materials)
    x = result.vertices
    asm = model.assembler
    _, _, blocks = model.element_derivatives(x)
    start = time.perf_counter()
    system = SymmetricSystem(asm.indptr, asm.cols, gauge_dofs(x))
    setup = 1000.0 * (time.perf_counter() - start)
    data = system.gauged(asm.hessian_data(blocks))
    factor = system.factor(data)
    rhs = np.random.default_rng(0).normal(size=asm.n)
    solve_ms = _median_ms(lambda: factor.solve(rhs), repeats) if factor.positive_definite else -1
    return [
        ("load average (1 min) at start", load, ""),
        ("whole morph (mesh, continuation, Newton)", solve_seconds, "s"),
        ("Newton steps", result.report.iterations, ""),
        ("mesh triangles", len(result.faces), ""),
        ("unknowns", asm.n, ""),
        ("Hessian entries", asm.nnz, ""),
        (
            "element derivatives with Hessians",
            _median_ms(lambda: model.element_derivatives(x), repeats),
            "ms",
        ),
        ("energy only (one line-search trial)", _median_ms(lambda: model.energy(x), repeats), "ms"),
        ("Hessian assembly", _median_ms(lambda: asm.hessian_data(blocks), repeats), "ms"),
        ("Newton system set-up (once per solve)", setup, "ms"),
        ("factorisation", _median_ms(lambda: system.factor(data), repeats), "ms"),
        ("Hessian positive definite at equilibrium", float(factor.positive_definite), ""),
        ("solve", solve_ms, "ms"),
    ]
