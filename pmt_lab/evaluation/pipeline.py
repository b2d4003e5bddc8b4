"""
pipeline.py
-----------
`evaluate`: one scan against one target, from meshes (or files) to numbers.

This is the function the CLI's ``evaluate`` command, the protocol's scan step and the
sample database call; it returns an `EvaluationResult` and writes nothing (see
`pmt_lab.evaluation.maps.write_outputs` for the files). Steps: import and validate both
meshes, check the scan's size against the target's, register (principal axes, four
hypotheses, ICP), optionally check the pose by a global search, measure every scan
vertex's deviation, place it in the target's edge shells, summarise.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from pmt_lab.errors import BadInputError
from pmt_lab.evaluation import plausibility
from pmt_lab.evaluation.chirality import Chirality, check_mirror
from pmt_lab.evaluation.closest import Backend, TriangleIndex
from pmt_lab.evaluation.deviation import DeviationStats, deviation_stats, signed_deviation
from pmt_lab.evaluation.meshes import ImportReport, check_scale, clean_mesh, load_mesh
from pmt_lab.evaluation.registration import (
    Pose,
    PoseCheck,
    Registration,
    register,
    verify_pose,
)
from pmt_lab.evaluation.shells import (
    EdgeMetric,
    FreeEdge,
    Shell,
    edge_distance_geodesic,
    shell_profile,
)
from pmt_lab.evaluation.tolerances import tol

logger = logging.getLogger(__name__)

MeshInput = trimesh.Trimesh | str | Path


@dataclass(frozen=True)
class EvaluationResult:
    """Everything `evaluate` measured.

    Attributes
    ----------
    scan, target : ImportReport
      What the importer read and dropped.
    target_mesh : trimesh.Trimesh
      The cleaned target, mm.
    scan_mesh : trimesh.Trimesh
      The cleaned scan moved into the target's frame by the registration, mm.
    registration : Registration
      Pose, per-hypothesis scores and iterations.
    pose_check : PoseCheck or None
      The global search's verdict when requested.
    deviation_mm : (n,) float
      Unsigned deviation per scan vertex, mm.
    signed_deviation_mm : (n,) float
      Signed deviation per scan vertex (sign of the target normal side), mm.
    closest_points : (n, 3) float
      Closest target point per scan vertex, mm.
    edge_distance_mm : (n,) float
      Distance of each closest point from the target's free edge, mm.
    edge_metric : str
      ``"euclidean"`` or ``"geodesic"`` (see `pmt_lab.evaluation.shells`).
    stats : DeviationStats
      Mean, median, RMS, P95, max in mm and %.
    shells : tuple of Shell
      Mean deviation per edge shell.
    seconds : float
      Wall time of the evaluation.
    timings : dict of str -> float
      Wall time per stage (``import``, ``register``, ``verify``, ``deviation``,
      ``shells``, ``mirror``), s. The target side (its import, closest-point index and free-edge
      candidate lists) runs on a worker thread beside the scan's import and the
      registration, so part of its work is counted in those stages.
    cpu_timings : dict of str -> float
      CPU time of the process per stage (all threads), s; on a shared machine the
      steadier figure (not in `as_dict`, which stays the CLI's JSON).
    chirality : Chirality or None
      The mirror-image check (`pmt_lab.evaluation.chirality`); None when the pose was
      given (no registration ran).
    """

    scan: ImportReport
    target: ImportReport
    target_mesh: trimesh.Trimesh = field(repr=False)
    scan_mesh: trimesh.Trimesh = field(repr=False)
    registration: Registration
    pose_check: PoseCheck | None
    deviation_mm: NDArray[np.float64] = field(repr=False)
    signed_deviation_mm: NDArray[np.float64] = field(repr=False)
    closest_points: NDArray[np.float64] = field(repr=False)
    edge_distance_mm: NDArray[np.float64] = field(repr=False)
    edge_metric: str
    stats: DeviationStats
    shells: tuple[Shell, ...]
    seconds: float
    timings: dict[str, float] = field(default_factory=dict)
    cpu_timings: dict[str, float] = field(default_factory=dict)
    chirality: Chirality | None = None
    coverage: float = 1.0
    """Fraction of the target's area the registered scan lies over
    (`pmt_lab.evaluation.plausibility.coverage`)."""

    @property
    def diagonal_mm(self) -> float:
        """Target bounding-box diagonal, mm."""
        return self.stats.diagonal_mm

    def as_dict(self, files: dict[str, str] | None = None) -> dict[str, Any]:
        """The ``evaluate`` JSON object of the CLI contract (plus detail keys).

        Parameters
        ----------
        files : dict, optional
          Output files by kind (``ply``, ``png``, …), as written by ``write_outputs``.
        """
        s = self.stats
        return {
            "diagonal_mm": s.diagonal_mm,
            "mean_deviation_mm": s.mean_mm,
            "mean_deviation_pct": s.mean_pct,
            "max_deviation_mm": s.max_mm,
            "max_deviation_pct": s.max_pct,
            "rms_deviation_mm": s.rms_mm,
            "median_deviation_mm": s.median_mm,
            "p95_deviation_mm": s.p95_mm,
            "pose": self.registration.pose.as_dict(),
            "shells": [
                {
                    "from_mm": sh.from_mm,
                    "to_mm": sh.to_mm,
                    "n": sh.n,
                    "mean_deviation_pct": sh.mean_deviation_pct,
                    "mean_deviation_mm": sh.mean_deviation_mm,
                }
                for sh in self.shells
            ],
            "files": dict(files or {}),
            "coverage": self.coverage,
            "edge_metric": self.edge_metric,
            "stats": s.as_dict(),
            "registration": self.registration.as_dict(),
            "pose_check": None if self.pose_check is None else self.pose_check.as_dict(),
            "chirality": None if self.chirality is None else self.chirality.as_dict(),
            "scan": self.scan.as_dict(),
            "target": self.target.as_dict(),
            "seconds": self.seconds,
            "timings": dict(self.timings),
        }


def prepare(mesh: MeshInput, role: str) -> tuple[trimesh.Trimesh, ImportReport]:
    """Load (if a path) and clean a scan or target; see `meshes.clean_mesh`."""
    if isinstance(mesh, trimesh.Trimesh):
        # A mesh object names itself through its metadata (a built-in target says which).
        source = str(mesh.metadata.get("name") or "<mesh>")
        return clean_mesh(mesh, role=role, source=source)
    path = Path(mesh)
    return clean_mesh(load_mesh(path, role=role), role=role, source=str(path))


@dataclass(frozen=True)
class _Target:
    """The cleaned target with its arrays (read once, on the worker) and index."""

    mesh: trimesh.Trimesh
    report: ImportReport
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    index: TriangleIndex


def _prepare_target(target: MeshInput, backend: Backend) -> _Target:
    """Load and clean the target and build its closest-point index."""
    if isinstance(target, trimesh.Trimesh):
        mesh, report = prepare(target, "target")
    else:
        # a target file is held to what `design` accepts, as read (cleaning keeps the
        # largest piece): one disk-like, manifold, consistently wound patch with a
        # single free edge
        from pmt_lab.design.targets import validate

        raw = load_mesh(Path(target), role="target")
        validate(raw.vertices, raw.faces, f"target {target}")
        mesh, report = clean_mesh(raw, role="target", source=str(target))
    tv = np.asarray(mesh.vertices, dtype=np.float64).view(np.ndarray)
    tf = np.asarray(mesh.faces, dtype=np.int64).view(np.ndarray)
    return _Target(mesh, report, tv, tf, TriangleIndex(tv, tf, backend=backend))


def _free_edge(target_job: Future[_Target]) -> FreeEdge:
    """The target's free edge with its per-face candidate lists built."""
    target = target_job.result()
    return FreeEdge(target.vertices, target.faces).prepare()


def evaluate(
    scan: MeshInput,
    target: MeshInput,
    *,
    verify: bool = False,
    seed: int = 0,
    edge_metric: EdgeMetric = "euclidean",
    backend: Backend = "auto",
    allow_mismatch: bool = False,
    pose: Pose | None = None,
) -> EvaluationResult:
    """Deviation of a scanned film from its target, as the paper reports it.

    Parameters
    ----------
    scan : trimesh.Trimesh or path
      The scan (STL/PLY/OBJ), mm, in any pose.
    target : trimesh.Trimesh or path
      The target surface, mm: a mesh object (e.g. from ``pmt_lab.design``) or a file.
    verify : bool
      Also run the independent global pose search (slower; ``--verify-pose``).
    seed : int
      Seed of every subsample and of the global search: equal inputs give equal results.
    edge_metric : {"euclidean", "geodesic"}
      How the distance from the target's free edge is measured for the shells.
    backend : {"auto", "numpy", "igl"}
      Closest-point backend (see `TriangleIndex`).
    allow_mismatch : bool
      Report a scan that does not fit the target at all instead of rejecting it.
    pose : Pose, optional
      A known scan -> target pose: skip the registration and measure in this pose (for
      scans already aligned by other means, and for tests with a known answer).

    Returns
    -------
    result : EvaluationResult

    Raises
    ------
    BadInputError
      Unreadable, empty or non-finite meshes, a scan in the wrong unit, a scan of
      something else.
    """
    began = time.perf_counter()
    timings: dict[str, float] = {}
    cpu_timings: dict[str, float] = {}
    mark = began
    cpu_mark = time.process_time()

    def lap(name: str) -> None:
        nonlocal mark, cpu_mark
        now, cpu_now = time.perf_counter(), time.process_time()
        timings[name] = now - mark
        cpu_timings[name] = cpu_now - cpu_mark
        mark, cpu_mark = now, cpu_now

    if edge_metric not in ("euclidean", "geodesic"):
        raise ValueError(f"edge_metric must be 'euclidean' or 'geodesic', got {edge_metric!r}")
    # The target side depends on the target alone: it is prepared on a worker thread
    # while this one imports the scan (numpy releases the GIL in both), and the free
    # edge's candidate lists are built there during the registration.
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pmt-eval-target")
    try:
        target_job = pool.submit(_prepare_target, target, backend)
        edge_job = pool.submit(_free_edge, target_job) if edge_metric == "euclidean" else None
        scan_mesh, scan_report = prepare(scan, "scan")
        prepared = target_job.result()
        target_mesh, target_report, index = prepared.mesh, prepared.report, prepared.index
        check_scale(scan_report, target_report)
        tv, tf = prepared.vertices, prepared.faces
        sv = np.asarray(scan_mesh.vertices, dtype=np.float64)
        sf = np.asarray(scan_mesh.faces, dtype=np.int64)
        if not allow_mismatch:
            plausibility.check_points(sv, scan_report.source)
            plausibility.check_area(sv, sf, tv, tf, scan_report.source)
        diagonal = target_report.diagonal_mm
        lap("import")
        logger.info(
            "registering %d scan vertices to %d target faces (%s backend)",
            len(sv),
            len(tf),
            index.backend,
        )
        if pose is None:
            reg = register(sv, sf, tv, tf, index=index, seed=seed)
        else:
            at_pose = index.query(pose.apply(sv))
            reg = Registration(pose, (), -1, 0, float(at_pose.distance.mean()), 0.0, at_pose)
        lap("register")
        check = None
        if verify:
            logger.info("global pose search (differential evolution) ...")
            check = verify_pose(sv, tv, index, reg.pose, seed=seed)
            lap("verify")

        moved = reg.pose.apply(sv)
        # The registration's final score already queried every vertex at this pose.
        found = reg.closest if reg.closest is not None else index.query(moved)
        deviation = found.distance
        signed = signed_deviation(moved, found, index)
        stats = deviation_stats(deviation, signed, diagonal)
        covered = plausibility.coverage(moved, sf, tv, tf, diagonal)
        if not allow_mismatch:
            plausibility.check_coverage(covered, scan_report.source)
            plausibility.check_curvature(moved, tv, scan_report.source)
        lap("deviation")
        if stats.mean_pct > 100.0 * tol.max_mean_deviation_fraction and not allow_mismatch:
            raise BadInputError(
                f"scan {scan_report.source} does not match target {target_report.source}: "
                f"after the best registration the mean deviation is {stats.mean_mm:.3g} mm "
                f"({stats.mean_pct:.1f} % of the target's {diagonal:.3g} mm diagonal, limit "
                f"{100.0 * tol.max_mean_deviation_fraction:g} %); is this a scan of this "
                "sample?"
            )
        mirror = None
        if pose is None:
            mirror = check_mirror(sv, sf, index, tv, tf, stats.mean_mm, diagonal, seed=seed)
            lap("mirror")
        if edge_job is not None:
            edge = edge_job.result().distance(found.points, found.face)
        else:
            edge = edge_distance_geodesic(target_mesh, found.points, found.face)
        shells = shell_profile(edge, deviation, diagonal)
        lap("shells")
    finally:
        # On an error, whatever the worker has not started is dropped; its current job
        # is waited for, so no evaluation work outlives the call.
        pool.shutdown(wait=True, cancel_futures=True)
    aligned = trimesh.Trimesh(moved, sf, process=False, validate=False)
    seconds = time.perf_counter() - began
    logger.info(
        "mean deviation %.3f mm (%.2f %%), max %.3f mm (%.2f %%), %.1f s",
        stats.mean_mm,
        stats.mean_pct,
        stats.max_mm,
        stats.max_pct,
        seconds,
    )
    return EvaluationResult(
        scan=scan_report,
        target=target_report,
        target_mesh=target_mesh,
        scan_mesh=aligned,
        registration=reg,
        pose_check=check,
        deviation_mm=deviation,
        signed_deviation_mm=signed,
        closest_points=found.points,
        edge_distance_mm=edge,
        edge_metric=edge_metric,
        stats=stats,
        shells=shells,
        seconds=seconds,
        timings=timings,
        cpu_timings=cpu_timings,
        chirality=mirror,
        coverage=covered,
    )
