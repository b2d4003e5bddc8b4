"""Shape evaluation: a 1 M-vertex scan against a 50 k-face target, end to end.

Prints the wall time of each stage and of the whole evaluation with the pure
numpy/scipy closest-point backend and, side by side in the same run, with the compiled
peer (libigl's AABB tree) when it is installed, plus both backends' closest-point time
alone. Goal (issue 7): the whole evaluation in ≤ 10 s on 2 cores.
"""

from __future__ import annotations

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
from pmt_lab.evaluation.registration import Pose

#: A dome with a ~60 mm bounding-box diagonal (the paper's size), about 50 k faces.
BASE, HEIGHT = 20.8, 9.0


def _target() -> trimesh.Trimesh:
    return synthetic.spherical_cap(BASE, HEIGHT, spacing=0.23)


def _scan(target: trimesh.Trimesh, vertices: int = 1_000_000) -> trimesh.Trimesh:
    """A film 4 % flatter than the target, rim lifted, rippled, noisy, in a random pose."""
    spacing = 0.23 * np.sqrt(len(target.vertices) / vertices)
    dense = synthetic.spherical_cap(BASE, HEIGHT, spacing=spacing)
    v = np.array(dense.vertices)
    r = np.linalg.norm(v[:, :2], axis=1) / BASE
    v[:, 2] = 0.96 * v[:, 2] + 0.6 * r**4 + 0.25 * np.sin(v[:, 0] / 4.0)
    v += np.random.default_rng(0).normal(0.0, 0.03, v.shape)
    pose = Pose(
        Rotation.from_euler("xyz", [20.0, -35.0, 50.0], degrees=True).as_matrix(),
        np.array([15.0, -7.0, 40.0]),
    )
    return trimesh.Trimesh(pose.apply(v), dense.faces, process=False)


def main() -> list[tuple[str, float, str]]:
    """Run the benchmark; rows of (what, value, unit)."""
    rows: list[tuple[str, float, str]] = []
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

        backends = [*(["igl"] if igl_available() else []), "numpy"]
        points = np.asarray(scan.vertices, dtype=np.float64)
        for backend in backends:
            t0 = time.perf_counter()
            result = evaluate(scan_path, target_path, backend=backend)  # type: ignore[arg-type]
            total = time.perf_counter() - t0
            for stage, seconds in result.timings.items():
                rows.append((f"[{backend}] stage: {stage}", seconds, "s"))
            rows.append((f"[{backend}] evaluate() end to end, from files", total, "s"))
            rows.append((f"[{backend}] mean deviation", result.stats.mean_mm, "mm"))
            index = TriangleIndex(target.vertices, target.faces, backend=backend)  # type: ignore[arg-type]
            moved = result.registration.pose.apply(points)
            t1 = time.perf_counter()
            index.query(moved)
            rows.append(
                (
                    f"[{backend}] exact closest point alone, 1 M points",
                    time.perf_counter() - t1,
                    "s",
                )
            )
            t2 = time.perf_counter()
            write_outputs(result, Path(tmp) / f"out-{backend}")
            rows.append(
                (f"[{backend}] write PLY + PNG maps + plots", time.perf_counter() - t2, "s")
            )
        if not igl_available():
            rows.append(("compiled peer (libigl) not installed", float("nan"), ""))
    return rows


if __name__ == "__main__":
    for what, value, unit in main():
        print(f"{what:<52} {value:>12.4g} {unit}")
