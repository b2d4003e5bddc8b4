"""``pmt-lab evaluate`` end to end against Open3D on the same files, in the same run.

The scan is the 1 M-vertex noisy dome of ``bench_evaluation`` (4 % flatter, rim lifted,
rippled, 0.03 mm noise, random pose), written as binary STL (the scanner's format) and
as binary PLY; the target is the 50 k-face dome as PLY. Each side runs as its own
process from the files, alternately (pmt-lab, Open3D, pmt-lab, Open3D, ... so both see
the same machine load), and is timed by wall clock and by the CPU time of the child:

- ``pmt-lab evaluate SCAN TARGET --out DIR --json``: import, registration, deviation,
  shells, PLY, PNG maps and plots, JSON;
- ``benchmarks/open3d_peer.py`` in an environment with Open3D (FPFH + RANSAC,
  point-to-point ICP, ``RaycastingScene`` distances, a coloured PLY).

Open3D is not a pmt-lab dependency. The benchmark uses the Python named by
``PMT_BENCH_OPEN3D_PYTHON``, else ``.venv-open3d/bin/python`` at the repository root
(``make .venv-open3d`` makes it); without one it says Open3D is missing and times pmt-lab
alone. ``PMT_BENCH_OPEN3D_REPEATS`` (default 2) runs per side and file type.

Goal (issue 21): pmt-lab's end-to-end time ≤ Open3D's for the same files.
"""

from __future__ import annotations

import importlib.util
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
REPEATS = int(os.environ.get("PMT_BENCH_OPEN3D_REPEATS", "2"))


def _sibling(name: str) -> Any:
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def open3d_python() -> str | None:
    """The Python of the environment with Open3D, or None if there is none."""
    named = os.environ.get("PMT_BENCH_OPEN3D_PYTHON")
    candidate = Path(named) if named else HERE.parent / ".venv-open3d" / "bin" / "python"
    if not candidate.exists():
        return None
    probe = subprocess.run([str(candidate), "-c", "import open3d"], capture_output=True)
    return str(candidate) if probe.returncode == 0 else None


def _timed(command: list[str]) -> tuple[float, float, dict[str, Any]]:
    """Run a command; return its wall time, its CPU time (user + system) and its JSON."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, cpu, json.loads(done.stdout)


def main() -> list[tuple[str, float, str]]:
    """Run the benchmark; rows of (what, value, unit)."""
    from pmt_lab.simulators.scanner import write_stl

    bench = _sibling("bench_evaluation")
    rows: list[tuple[str, float, str]] = [("load average (1 min) at start", os.getloadavg()[0], "")]
    peer = open3d_python()
    if peer is None:
        rows.append(("Open3D missing (PMT_BENCH_OPEN3D_PYTHON / .venv-open3d)", float("nan"), ""))
    pmt_lab = str(Path(sys.executable).parent / "pmt-lab")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        target = bench._target()
        scan = bench._scan(target)
        target_path = folder / "target.ply"
        target.export(str(target_path))
        scans = {"STL": folder / "scan.stl", "PLY": folder / "scan.ply"}
        write_stl(scan, scans["STL"])
        scan.export(str(scans["PLY"]))
        rows.append(("scan vertices", float(len(scan.vertices)), ""))
        # One untimed evaluation: numba's cache filled (it is, after `make`) and files read once.
        subprocess.run(
            [pmt_lab, "evaluate", str(scans["PLY"]), str(target_path), "--out", str(folder / "w")],
            capture_output=True,
            check=True,
        )
        for kind, scan_path in scans.items():
            best: dict[str, tuple[float, float]] = {}
            for rep in range(REPEATS):
                out = folder / f"pmt-{kind}-{rep}"
                command = [pmt_lab, "evaluate", str(scan_path), str(target_path)]
                wall, cpu, report = _timed([*command, "--out", str(out), "--json"])
                rows.append((f"[{kind} {rep + 1}] pmt-lab evaluate: wall", wall, "s"))
                rows.append((f"[{kind} {rep + 1}] pmt-lab evaluate: CPU", cpu, "s"))
                rows.append(
                    (
                        f"[{kind} {rep + 1}] pmt-lab mean deviation",
                        report["mean_deviation_mm"],
                        "mm",
                    )
                )
                best["pmt-lab"] = min(best.get("pmt-lab", (wall, cpu)), (wall, cpu))
                if peer is None:
                    continue
                o3d_out = folder / f"o3d-{kind}-{rep}"
                script = str(HERE / "open3d_peer.py")
                wall, cpu, o3d = _timed(
                    [peer, script, str(scan_path), str(target_path), str(o3d_out)]
                )
                rows.append((f"[{kind} {rep + 1}] Open3D: wall", wall, "s"))
                rows.append((f"[{kind} {rep + 1}] Open3D: CPU", cpu, "s"))
                for step in ("read", "fpfh_ransac", "icp", "distance", "write_ply"):
                    rows.append((f"[{kind} {rep + 1}] Open3D step {step}", o3d[f"{step}_s"], "s"))
                rows.append(
                    (f"[{kind} {rep + 1}] Open3D mean deviation", o3d["mean_deviation_mm"], "mm")
                )
                best["Open3D"] = min(best.get("Open3D", (wall, cpu)), (wall, cpu))
            if "Open3D" in best:
                rows.append(
                    (
                        f"[{kind}] pmt-lab / Open3D, best wall",
                        best["pmt-lab"][0] / best["Open3D"][0],
                        "",
                    )
                )
    rows.append(("load average (1 min) at end", os.getloadavg()[0], ""))
    return rows
