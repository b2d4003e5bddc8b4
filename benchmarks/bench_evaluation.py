"""Shape evaluation: a 1 M-vertex scan against a 50 k-face target, end to end.

Prints the wall and CPU time of each stage and of the whole evaluation with the compiled
closest-point backend (libigl's AABB tree) when it is installed, twice from the binary
PLY and once from the same scan as a binary STL (the scanner's format, every corner
stored per face), and, side by side in the same run, both backends' exact closest-point
time alone; the pure numpy/scipy backend's end-to-end run only with ``PMT_BENCH_NUMPY=1``
(it takes minutes). The 1-minute load average before and after says how busy the shared
machine was (2 cores: a load above 2 means the benchmark waited for a core). Then the hypothesis
ranking before/after: every hypothesis scored on all vertices (``score_points`` = all,
the old rule) against the 40 k scoring subsample, alternating, with the mean each gives;
and the simulated scanner's default-resolution scan of the same dome (about 270 k
vertices, binary STL) end to end. Goal (issue 7): the whole evaluation in ≤ 10 s on 2
cores. The machine is shared: CPU time is the steadier figure.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from pmt_lab.evaluation import evaluate, synthetic
from pmt_lab.evaluation.closest import TriangleIndex, igl_available
from pmt_lab.evaluation.maps import write_outputs
from pmt_lab.evaluation.meshes import clean_mesh, load_mesh
from pmt_lab.evaluation.registration import Pose, register
from pmt_lab.simulators.scanner import scan_surface, write_stl

#: A dome with a ~60 mm bounding-box diagonal (the paper's size), about 50 k faces.
BASE, HEIGHT = 20.8, 9.0


def _target() -> trimesh.Trimesh:
    return synthetic.spherical_cap(BASE, HEIGHT, spacing=0.23)


def _scan(
    target: trimesh.Trimesh, vertices: int = 1_000_000, posed: bool = True
) -> trimesh.Trimesh:
    """A film 4 % flatter than the target, rim lifted, rippled, noisy, in a random pose
    (in the target's frame if not ``posed``)."""
    spacing = 0.23 * np.sqrt(len(target.vertices) / vertices)
    dense = synthetic.spherical_cap(BASE, HEIGHT, spacing=spacing)
    v = np.array(dense.vertices)
    r = np.linalg.norm(v[:, :2], axis=1) / BASE
    v[:, 2] = 0.96 * v[:, 2] + 0.6 * r**4 + 0.25 * np.sin(v[:, 0] / 4.0)
    v += np.random.default_rng(0).normal(0.0, 0.03, v.shape)
    if not posed:
        return trimesh.Trimesh(v, dense.faces, process=False)
    pose = Pose(
        Rotation.from_euler("xyz", [20.0, -35.0, 50.0], degrees=True).as_matrix(),
        np.array([15.0, -7.0, 40.0]),
    )
    return trimesh.Trimesh(pose.apply(v), dense.faces, process=False)


def _timed_evaluate(
    rows: list[tuple[str, float, str]], label: str, scan: Path, target: Path, backend: str
) -> object:
    c0, t0 = time.process_time(), time.perf_counter()
    result = evaluate(scan, target, backend=backend)  # type: ignore[arg-type]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    for stage, seconds in result.timings.items():
        rows.append((f"[{label}] stage: {stage} (wall)", seconds, "s"))
        rows.append((f"[{label}] stage: {stage} (CPU)", result.cpu_timings[stage], "s"))
    rows.append((f"[{label}] evaluate() end to end, from files (wall)", wall, "s"))
    rows.append((f"[{label}] evaluate() end to end, from files (CPU)", cpu, "s"))
    rows.append((f"[{label}] mean deviation", result.stats.mean_mm, "mm"))
    return result


def main() -> list[tuple[str, float, str]]:
    """Run the benchmark; rows of (what, value, unit)."""
    rows: list[tuple[str, float, str]] = []
    rows.append(("load average (1 min) at start, 2 cores", os.getloadavg()[0], ""))
    target = _target()
    scan = _scan(target)
    rows.append(("target faces", float(len(target.faces)), ""))
    rows.append(("target bounding-box diagonal", float(np.linalg.norm(target.extents)), "mm"))
    rows.append(("scan vertices", float(len(scan.vertices)), ""))
    with tempfile.TemporaryDirectory() as tmp:
        scan_path = Path(tmp) / "scan.ply"
        target_path = Path(tmp) / "target.ply"
        scan.export(str(scan_path))
        target.export(str(target_path))
        t0 = time.perf_counter()
        clean_mesh(load_mesh(scan_path))
        rows.append(("load + clean scan (binary PLY)", time.perf_counter() - t0, "s"))

        backends = ["igl"] if igl_available() else []
        if not backends or os.environ.get("PMT_BENCH_NUMPY"):
            backends.append("numpy")
        points = np.asarray(scan.vertices, dtype=np.float64)
        result = None
        for backend in backends:
            result = _timed_evaluate(rows, backend, scan_path, target_path, backend)
            t2 = time.perf_counter()
            write_outputs(result, Path(tmp) / f"out-{backend}")  # type: ignore[arg-type]
            rows.append(
                (f"[{backend}] write PLY + PNG maps + plots", time.perf_counter() - t2, "s")
            )
        assert result is not None
        if igl_available():
            _timed_evaluate(rows, "igl, run 2", scan_path, target_path, "igl")
            stl_path = Path(tmp) / "scan.stl"
            write_stl(scan, stl_path)
            _timed_evaluate(rows, "igl, 1 M binary STL", stl_path, target_path, "igl")
        moved = result.registration.pose.apply(points)  # type: ignore[attr-defined]
        for backend in ["igl"] if igl_available() else []:
            index = TriangleIndex(target.vertices, target.faces, backend=backend)  # type: ignore[arg-type]
            t1 = time.perf_counter()
            index.query(moved)
            rows.append(
                (
                    f"[{backend}] exact closest point alone, 1 M points",
                    time.perf_counter() - t1,
                    "s",
                )
            )
        index = TriangleIndex(target.vertices, target.faces, backend="numpy")
        t1 = time.perf_counter()
        index.query(moved)
        rows.append(
            ("[numpy] exact closest point alone, 1 M points", time.perf_counter() - t1, "s")
        )
        if not igl_available():
            rows.append(("compiled peer (libigl) not installed", float("nan"), ""))

        # Hypothesis ranking before (all vertices) / after (scoring subsample), alternating.
        sv, sf = np.asarray(scan.vertices), np.asarray(scan.faces)
        tv, tf = np.asarray(target.vertices), np.asarray(target.faces)
        index = TriangleIndex(tv, tf)
        for rep in range(2):
            for label, score_points in (("before: all vertices", len(sv)), ("after: 40 k", None)):
                kwargs = {} if score_points is None else {"score_points": score_points}
                c0, t0 = time.process_time(), time.perf_counter()
                reg = register(sv, sf, tv, tf, index=index, **kwargs)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                tag = f"[register, ranking {label}, run {rep + 1}]"
                rows.append((f"{tag} wall", wall, "s"))
                rows.append((f"{tag} CPU", cpu, "s"))
                rows.append((f"{tag} mean", reg.mean_distance_mm, "mm"))

        # The simulated scanner's default-resolution scan of the same dome, as STL.
        scanned = scan_surface(tv, tf, seed=0)
        stl = Path(tmp) / "scanner.stl"
        write_stl(scanned, stl)
        rows.append(("[scanner STL] scan vertices", float(len(scanned.vertices)), ""))
        _timed_evaluate(rows, "scanner STL", stl, target_path, "auto")
    rows.append(("load average (1 min) at end, 2 cores", os.getloadavg()[0], ""))
    return rows


if __name__ == "__main__":
    for what, value, unit in main():
        print(f"{what:<60} {value:>12.4g} {unit}")
