"""Design time and peak memory per built-in target at paper size (goal: <= 10 s each),
and an imported 50 000-face mesh designed end to end (goal: <= 20 s).

Run with ``.venv/bin/python benchmarks/run.py design``. Time is wall time of one design
(budget search included); peak memory is the tracemalloc peak of Python and numpy
allocations during a second, traced run (not the process RSS). The imported mesh is a
bowl ``z = -(x² + y²) / 70`` cut to a 44 mm disk from a 180 × 180 grid of right
triangles (about 50 000 faces, a staircase outline), written as STL and designed as the
CLI does it: read, validate, resample at the default cell, design with remedies. CPU
time is printed too: the machine is shared, so wall time is noisy.
"""

from __future__ import annotations

import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from pmt_lab.design.pipeline import DesignParameters, design
from pmt_lab.design.targets import BUILTIN_TARGETS, builtin_target


def _dense_disk(path: Path, n: int = 180, half: float = 22.0) -> int:
    import trimesh

    xs = np.linspace(-half, half, n + 1)
    x, y = (a.ravel() for a in np.meshgrid(xs, xs))
    vertices = np.column_stack([x, y, -(x**2 + y**2) / 70.0])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = (
        idx[:-1, :-1].ravel(),
        idx[:-1, 1:].ravel(),
        idx[1:, 1:].ravel(),
        idx[1:, :-1].ravel(),
    )
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    centre = vertices[faces].mean(axis=1)
    faces = faces[np.hypot(centre[:, 0], centre[:, 1]) < half]
    trimesh.Trimesh(vertices, faces).export(path)
    return len(faces)


def _imported_rows() -> list[tuple[str, float, str]]:
    from pmt_lab.design.intake import TargetRequest, prepare_target
    from pmt_lab.design.remedies import design_with_remedies

    rows: list[tuple[str, float, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "dense-disk.stl"
        faces = _dense_disk(path)
        for perimeter in ("none", "full"):
            start, cpu = time.perf_counter(), time.process_time()
            target, source = prepare_target(TargetRequest(str(path)))
            resampled = time.perf_counter() - start
            result = design_with_remedies(
                target, DesignParameters(perimeter=perimeter), None, source
            )
            seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
            tag = f"imported {faces}-face disk ({perimeter})"
            rows += [
                (f"{tag} read + resample time", resampled, "s"),
                (f"{tag} design time (all stages)", seconds, "s"),
                (f"{tag} CPU time", cpu, "s"),
                (f"{tag} cells", len(result.target.faces), ""),
                (f"{tag} remedies used", len(result.remedies), ""),
                (f"{tag} polygon spread", result.spread_ratio, ""),
                (f"{tag} pattern width", result.lcd_size[0], "mm"),
                (f"{tag} pattern height", result.lcd_size[1], "mm"),
            ]
    return rows + _imported_rows()


def main() -> list[tuple[str, float, str]]:
    """Design each built-in target (default size and cells) in each perimeter mode."""
    rows: list[tuple[str, float, str]] = []
    builtin_target("dome", rings=1)  # imports (trimesh, shapely) out of the timings
    for name in BUILTIN_TARGETS:
        for perimeter in ("none", "full"):
            target = builtin_target(name)
            params = DesignParameters(perimeter=perimeter)
            start, cpu = time.perf_counter(), time.process_time()
            result = design(target, params)
            seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
            # memory in a second run: tracemalloc slows the code it watches
            tracemalloc.start()
            design(target, params)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            w, h = result.lcd_size
            tag = f"{name} ({perimeter})"
            rows += [
                (f"{tag} design time", seconds, "s"),
                (f"{tag} CPU time", cpu, "s"),
                (f"{tag} peak memory", peak / 2**20, "MiB"),
                (f"{tag} solver iterations (final solve)", result.solution.iterations, ""),
                (f"{tag} budget trials", len(result.budget_trials), ""),
                (f"{tag} developability residual", result.solution.developability_residual, "rad"),
                (f"{tag} unfold disagreement", result.flat.disagreement, "rel"),
                (f"{tag} pattern width", w, "mm"),
                (f"{tag} pattern height", h, "mm"),
                (f"{tag} pattern/target diagonal ratio", result.pattern_ratio, ""),
                (f"{tag} polygon spread (budget measure)", result.spread_ratio, ""),
            ]
            if perimeter == "full":
                # 1: by the solve (boundary tucks flat), 0: by construction (the fallback)
                rows.append(
                    (f"{tag} perimeter by the solve", float(result.perimeter_method == "solve"), "")
                )
    return rows + _imported_rows()
