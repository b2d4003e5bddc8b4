"""The Open3D peer of ``pmt-lab evaluate``: the same scan and target, Open3D's usual pipeline.

Run by ``benchmarks/bench_open3d.py`` with the Python of a separate environment that has
Open3D (it is not a pmt-lab dependency), so this file imports nothing of pmt-lab:

    PYTHON open3d_peer.py SCAN TARGET OUT_DIR

Steps, each timed: read both meshes (the scan's repeated STL corners merged); global
registration by FPFH features and RANSAC on 1 mm voxel samples; point-to-point ICP on
0.5 mm samples against the target's vertices (point-to-plane slides off a dome: it ended
at 8-19 mm mean deviation from the RANSAC pose here, point-to-point at 0.23 mm, as
pmt-lab; a dome has no friction against sliding along itself); the distance of every scan
vertex to the target triangles (``RaycastingScene.compute_distance``, Embree); the
deviation as a coloured PLY (0 % blue → 5 % red of the target diagonal, jet-like ramp).
Prints one JSON object: seconds per step, mean and max deviation in mm.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d  # type: ignore[import-not-found]  # its own environment


def _ramp(fraction: np.ndarray) -> np.ndarray:
    """A jet-like blue → cyan → yellow → red ramp, (n,) in [0, 1] → (n, 3) in [0, 1]."""
    f = np.clip(fraction, 0.0, 1.0)[:, None]
    ramp = np.hstack([1.5 - np.abs(4 * f - 3), 1.5 - np.abs(4 * f - 2), 1.5 - np.abs(4 * f - 1)])
    return np.asarray(np.clip(ramp, 0.0, 1.0), dtype=np.float64)


def main(scan_path: str, target_path: str, out_dir: str) -> dict[str, float]:
    """Evaluate the scan against the target; return timings (s) and deviations (mm)."""
    o3d.utility.random.seed(0)
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    scan = o3d.io.read_triangle_mesh(scan_path)
    scan.remove_duplicated_vertices()
    target = o3d.io.read_triangle_mesh(target_path)
    target.remove_duplicated_vertices()
    seconds["read"] = time.perf_counter() - t

    t = time.perf_counter()
    scan_points = o3d.geometry.PointCloud(scan.vertices)
    target_points = o3d.geometry.PointCloud(target.vertices)
    voxel = 1.0
    coarse = []
    for cloud in (scan_points, target_points):
        down = cloud.voxel_down_sample(voxel)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        features = o3d.pipelines.registration.compute_fpfh_feature(
            down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)
        )
        coarse.append((down, features))
    (src, src_f), (dst, dst_f) = coarse
    ransac = o3d.pipelines.registration.registration_ransac_based_on_feature_matching(
        src,
        dst,
        src_f,
        dst_f,
        True,
        1.5 * voxel,
        o3d.pipelines.registration.TransformationEstimationPointToPoint(False),
        3,
        [
            o3d.pipelines.registration.CorrespondenceCheckerBasedOnEdgeLength(0.9),
            o3d.pipelines.registration.CorrespondenceCheckerBasedOnDistance(1.5 * voxel),
        ],
        o3d.pipelines.registration.RANSACConvergenceCriteria(100000, 0.999),
    )
    seconds["fpfh_ransac"] = time.perf_counter() - t

    t = time.perf_counter()
    fine = scan_points.voxel_down_sample(0.5 * voxel)
    icp = o3d.pipelines.registration.registration_icp(
        fine,
        target_points,
        2 * voxel,
        ransac.transformation,
        o3d.pipelines.registration.TransformationEstimationPointToPoint(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50),
    )
    seconds["icp"] = time.perf_counter() - t

    t = time.perf_counter()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(target))
    scan.transform(icp.transformation)
    points = o3d.core.Tensor(np.asarray(scan.vertices, dtype=np.float32))
    distance = scene.compute_distance(points).numpy().astype(np.float64)
    seconds["distance"] = time.perf_counter() - t

    t = time.perf_counter()
    diagonal = float(np.linalg.norm(target.get_max_bound() - target.get_min_bound()))
    scan.vertex_colors = o3d.utility.Vector3dVector(_ramp(distance / (0.05 * diagonal)))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    o3d.io.write_triangle_mesh(str(out / "deviation.ply"), scan)
    seconds["write_ply"] = time.perf_counter() - t
    return {
        **{f"{k}_s": v for k, v in seconds.items()},
        "vertices": float(len(scan.vertices)),
        "mean_deviation_mm": float(distance.mean()),
        "max_deviation_mm": float(distance.max()),
        "icp_fitness": float(icp.fitness),
    }


if __name__ == "__main__":
    print(json.dumps(main(*sys.argv[1:4])))
