"""The simulated structured-light scanner: time for a default-resolution scan.

Scans the paper-size dome, saddle and gyroid targets (``pmt_lab.design.targets``) and a
fine spherical cap at the default ray spacing (a few hundred thousand vertices) and
prints the time to sample and triangulate and to write the binary STL.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from pmt_lab.design.targets import builtin_target
from pmt_lab.evaluation import synthetic
from pmt_lab.simulators.scanner import DEFAULT_SPACING_MM, scan_surface, write_stl


def main() -> list[tuple[str, float, str]]:
    """Run the benchmark; rows of (what, value, unit)."""
    rows: list[tuple[str, float, str]] = [("ray spacing", DEFAULT_SPACING_MM, "mm")]
    surfaces = {name: builtin_target(name) for name in ("dome", "saddle", "gyroid")}
    cap = synthetic.spherical_cap(20.8, 9.0, spacing=0.23)
    meshes = {n: (t.vertices, t.faces) for n, t in surfaces.items()}
    meshes["cap (50 k faces)"] = (np.asarray(cap.vertices), np.asarray(cap.faces))
    with tempfile.TemporaryDirectory() as tmp:
        for name, (v, f) in meshes.items():
            t0 = time.perf_counter()
            scan = scan_surface(v, f, seed=0)
            seconds = time.perf_counter() - t0
            rows.append((f"[{name}] scan vertices", float(len(scan.vertices)), ""))
            rows.append((f"[{name}] scan_surface", seconds, "s"))
            t0 = time.perf_counter()
            write_stl(scan, Path(tmp) / "scan.stl")
            rows.append((f"[{name}] write_stl", time.perf_counter() - t0, "s"))
    return rows
