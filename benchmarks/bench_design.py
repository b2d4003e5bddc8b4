"""Design time and peak memory per built-in target at paper size (goal: <= 10 s each).

Run with ``.venv/bin/python benchmarks/run.py design``. Time is wall time of one design
(budget search included); peak memory is the tracemalloc peak of Python and numpy
allocations during a second, traced run (not the process RSS).
"""

from __future__ import annotations

import time
import tracemalloc

from pmt_lab.design.pipeline import DesignParameters, design
from pmt_lab.design.targets import BUILTIN_TARGETS, builtin_target


def main() -> list[tuple[str, float, str]]:
    """Design each built-in target (default size and cells) in each perimeter mode."""
    rows: list[tuple[str, float, str]] = []
    builtin_target("dome", rings=1)  # imports (trimesh, shapely) out of the timings
    for name in BUILTIN_TARGETS:
        for perimeter in ("none", "full"):
            target = builtin_target(name)
            params = DesignParameters(perimeter=perimeter)
            start = time.perf_counter()
            result = design(target, params)
            seconds = time.perf_counter() - start
            # memory in a second run: tracemalloc slows the code it watches
            tracemalloc.start()
            design(target, params)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            w, h = result.lcd_size
            tag = f"{name} ({perimeter})"
            rows += [
                (f"{tag} design time", seconds, "s"),
                (f"{tag} peak memory", peak / 2**20, "MiB"),
                (f"{tag} solver iterations (final solve)", result.solution.iterations, ""),
                (f"{tag} budget trials", len(result.budget_trials), ""),
                (f"{tag} developability residual", result.solution.developability_residual, "rad"),
                (f"{tag} unfold disagreement", result.flat.disagreement, "rel"),
                (f"{tag} pattern width", w, "mm"),
                (f"{tag} pattern height", h, "mm"),
                (f"{tag} pattern/target diagonal ratio", result.pattern_ratio, ""),
            ]
            if perimeter == "full":
                # 1: by the solve (boundary tucks flat), 0: by construction (the fallback)
                rows.append(
                    (f"{tag} perimeter by the solve", float(result.perimeter_method == "solve"), "")
                )
    return rows
