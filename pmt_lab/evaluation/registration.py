"""
registration.py
---------------
Rigid alignment of a scan to its target, as the paper does it.

Principal-axis frames of both surfaces give four proper-rotation starting poses (the
sign ambiguity of the axes, with det = +1: never a reflection, never a scale); rigid
point-to-point ICP runs from each to convergence on a fixed-seed subsample of scan
vertices; the converged pose with the lowest mean point-to-surface distance wins and is
polished by a damped Gauss-Newton step on the point-to-surface distance. The ranking uses
the exact distances of a fixed-seed 40 k-vertex subsample (every vertex of a smaller
scan), with a tie rule for symmetric targets and an all-vertex fallback where the
subsample cannot separate two hypotheses (`score_hypotheses`); only the final pose is
queried on every vertex. An independent global search (scipy's differential evolution
over the six pose parameters) checks the result on request.

Poses map scan coordinates onto target coordinates: ``x_target = R @ x_scan + t``.
This module never reads files and never changes the meshes it is given.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import differential_evolution, least_squares
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from pmt_lab.evaluation.closest import ClosestPoints, TriangleIndex
from pmt_lab.evaluation.tolerances import tol

logger = logging.getLogger(__name__)

#: The four axis-sign patterns with an even number of flips: proper rotations only.
SIGN_HYPOTHESES: tuple[tuple[float, float, float], ...] = (
    (1.0, 1.0, 1.0),
    (-1.0, -1.0, 1.0),
    (-1.0, 1.0, -1.0),
    (1.0, -1.0, -1.0),
)


@dataclass(frozen=True)
class Pose:
    """A rigid motion ``x -> R @ x + t`` (mm).

    Attributes
    ----------
    rotation : (3, 3) float
      Proper rotation matrix (det = +1).
    translation : (3,) float
      Translation, mm.
    """

    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]

    @classmethod
    def identity(cls) -> Pose:
        """The pose that changes nothing."""
        return cls(np.eye(3), np.zeros(3))

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Move points: (n, 3) mm -> (n, 3) mm."""
        p = np.asanyarray(points, dtype=np.float64)
        return p @ self.rotation.T + self.translation

    def compose(self, first: Pose) -> Pose:
        """The pose ``self ∘ first`` (apply ``first``, then ``self``)."""
        return Pose(
            self.rotation @ first.rotation, self.rotation @ first.translation + self.translation
        )

    def inverse(self) -> Pose:
        """The inverse motion."""
        rt = self.rotation.T
        return Pose(rt, -rt @ self.translation)

    def matrix(self) -> NDArray[np.float64]:
        """(4, 4) homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def as_dict(self) -> dict[str, list[Any]]:
        """Plain-JSON form: ``rotation`` (3 × 3) and ``translation`` (3)."""
        return {"rotation": self.rotation.tolist(), "translation": self.translation.tolist()}


def rotation_angle(rotation: ArrayLike) -> float:
    """Angle of a rotation matrix, radians in [0, π]."""
    r = np.asanyarray(rotation, dtype=np.float64)
    return float(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)))


def pose_difference(a: Pose, b: Pose, points: ArrayLike) -> tuple[float, float]:
    """How far apart two poses are on a set of points.

    Returns
    -------
    angle : float
      Rotation angle of ``a.R @ b.Rᵀ``, radians.
    displacement : float
      Distance between the two images of the centroid of ``points``, mm.
    """
    c = np.asanyarray(points, dtype=np.float64).mean(axis=0)
    angle = rotation_angle(a.rotation @ b.rotation.T)
    return angle, float(np.linalg.norm(a.apply(c[None])[0] - b.apply(c[None])[0]))


def surface_moments(
    vertices: ArrayLike, faces: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Area-weighted centroid and covariance of a triangulated surface.

    Uses the exact moments of each triangle (so vertex density does not bias the frame):
    ``∫ x dA = A (a + b + c) / 3`` and ``∫ x xᵀ dA = A / 12 (a aᵀ + b bᵀ + c cᵀ + s sᵀ)``
    with ``s = a + b + c``.

    Parameters
    ----------
    vertices : (v, 3) float
      Mesh vertices, mm.
    faces : (m, 3) int
      Triangles.

    Returns
    -------
    centroid : (3,) float
      Area centroid, mm.
    covariance : (3, 3) float
      Second central moment per unit area, mm².
    area : float
      Total area, mm².
    """
    v = np.asanyarray(vertices, dtype=np.float64)
    f = np.asanyarray(faces, dtype=np.int64)
    # Centre first for numerical accuracy.
    shift = v.mean(axis=0)
    # One coordinate at a time, corners gathered from contiguous columns: no (m, 3, 3)
    # corner array (a 1 M-vertex scan's is 150 MB, and gathering it dominated).
    columns = [np.ascontiguousarray(v[:, i] - shift[i]) for i in range(3)]
    corner_ids = np.ascontiguousarray(f.T)
    x0, x1, x2 = [[c[corner_ids[k]] for c in columns] for k in range(3)]
    e1 = [x1[i] - x0[i] for i in range(3)]
    e2 = [x2[i] - x0[i] for i in range(3)]
    nx = e1[1] * e2[2] - e1[2] * e2[1]
    ny = e1[2] * e2[0] - e1[0] * e2[2]
    nz = e1[0] * e2[1] - e1[1] * e2[0]
    area = 0.5 * np.sqrt(nx * nx + ny * ny + nz * nz)
    total = float(area.sum())
    s = np.stack([x0[i] + x1[i] + x2[i] for i in range(3)])  # (3, m)
    first = (s @ area) / (3.0 * total)
    # Σ_m A_m Σ_k x_mk x_mkᵀ = Σ_v w_v x_v x_vᵀ with w_v the area of the faces at v, and
    # Σ_m A_m s_m s_mᵀ: two BLAS products (an einsum over millions of faces is an order
    # of magnitude slower).
    w = np.bincount(corner_ids.ravel(), weights=np.tile(area, 3), minlength=len(v))
    centred = np.stack(columns, axis=1)
    second = (centred.T * w) @ centred + (s * area) @ s.T
    second /= 12.0 * total
    covariance = second - np.outer(first, first)
    return first + shift, covariance, total


def principal_frame(
    vertices: ArrayLike, faces: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Principal axes of a surface as a right-handed frame.

    Returns
    -------
    centroid : (3,) float
      Area centroid, mm.
    axes : (3, 3) float
      Columns are the principal directions, by decreasing variance; det = +1.
    variances : (3,) float
      Variance along each axis, mm².
    """
    centroid, cov, _ = surface_moments(vertices, faces)
    values, vectors = np.linalg.eigh(cov)
    order = np.argsort(values)[::-1]
    axes = vectors[:, order]
    if np.linalg.det(axes) < 0.0:
        axes[:, 2] *= -1.0
    return centroid, axes, values[order]


def kabsch(source: ArrayLike, target: ArrayLike, weights: ArrayLike | None = None) -> Pose:
    """Least-squares rigid motion taking ``source`` onto ``target`` (no scale, no mirror).

    Parameters
    ----------
    source, target : (n, 3) float
      Corresponding points, mm.
    weights : (n,) float, optional
      Non-negative weights.

    Returns
    -------
    pose : Pose
      Minimises ``Σ w |R s + t - q|²`` over proper rotations (det = +1).
    """
    s = np.asanyarray(source, dtype=np.float64)
    q = np.asanyarray(target, dtype=np.float64)
    w = np.ones(len(s)) if weights is None else np.asanyarray(weights, dtype=np.float64)
    w = w / w.sum()
    cs = w @ s
    cq = w @ q
    h = (s - cs).T @ ((q - cq) * w[:, None])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return Pose(r, cq - r @ cs)


@dataclass(frozen=True)
class IcpRun:
    """One ICP run from one starting pose.

    Attributes
    ----------
    start : Pose
      Initial pose.
    pose : Pose
      Converged (or last) pose.
    iterations : int
      Point-to-point ICP iterations done.
    converged : bool
      True if the run met a stopping tolerance before its iteration cap (for a full
      hypothesis run: the Gauss-Newton polish that follows the point-to-point stage).
    polish_iterations : int
      Gauss-Newton (damped point-to-plane) steps after the point-to-point stage.
    mean_distance_mm : float
      Mean point-to-surface distance of the ICP subsample at ``pose``, mm.
    history : tuple of float
      Mean subsample distance after each iteration, mm.
    """

    start: Pose
    pose: Pose
    iterations: int
    converged: bool
    mean_distance_mm: float
    history: tuple[float, ...] = field(repr=False)
    polish_iterations: int = 0


def icp_point_to_point(
    points: ArrayLike,
    index: TriangleIndex,
    start: Pose,
    max_iterations: int = tol.icp_max_iterations,
    relative: float = tol.icp_relative,
) -> IcpRun:
    """Rigid point-to-point ICP against the exact closest points of a mesh.

    Each iteration finds the closest target-surface point of every moved scan point and
    solves the Kabsch problem for the increment. Stops when the mean distance changes by
    less than ``relative`` (relative), when an increment is below ``tol.icp_rotation`` and
    ``tol.icp_translation``, or after ``max_iterations``.

    Parameters
    ----------
    points : (n, 3) float
      Scan points (a subsample), scan coordinates, mm.
    index : TriangleIndex
      Target mesh.
    start : Pose
      Initial pose, scan -> target.

    Returns
    -------
    run : IcpRun
    """
    p = np.asanyarray(points, dtype=np.float64)
    pose = start
    history: list[float] = []
    previous = np.inf
    converged = False
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 - reported below
        moved = pose.apply(p)
        found = index.query(moved, exact=False)
        mean = float(found.distance.mean())
        step = kabsch(moved, found.points)
        pose = step.compose(pose)
        history.append(mean)
        if abs(previous - mean) <= relative * max(mean, 1e-12):
            converged = True
            break
        previous = mean
    final = float(index.query(pose.apply(p), exact=False).distance.mean())
    return IcpRun(start, pose, iterations, converged, final, tuple(history))


def refine_pose(
    points: ArrayLike,
    index: TriangleIndex,
    start: Pose,
    max_iterations: int = tol.refine_max_iterations,
    exact: bool = True,
) -> tuple[Pose, int, bool, float]:
    """Polish a pose by damped Gauss-Newton on the squared point-to-surface distance.

    The residual of a point is its distance to the surface; its gradient is the unit
    vector from the closest point (the face normal for points over a face), so this is
    point-to-plane ICP with exact re-projection. Levenberg-Marquardt damping
    ``H + λ tr(H)/6 I`` keeps it stable on a spherical cap, where rotations about the
    sphere centre leave the residual unchanged; a step is kept only if the RMS distance
    drops, so the polish can never make the fit worse.

    Parameters
    ----------
    points : (n, 3) float
      Scan points, scan coordinates, mm.
    index : TriangleIndex
      Target mesh.
    start : Pose
      Pose to polish.
    max_iterations : int
      Cap on steps.
    exact : bool
      Certified closest points throughout (see `TriangleIndex.query`); the hypothesis
      stage passes False, the final polish True.

    Returns
    -------
    pose : Pose
      Polished pose.
    iterations : int
      Accepted plus rejected steps.
    converged : bool
      True if a tolerance was met before ``max_iterations``.
    rms : float
      RMS point-to-surface distance at ``pose``, mm.
    """
    p = np.asanyarray(points, dtype=np.float64)
    pose = start
    lam = 1e-3
    moved = pose.apply(p)
    found = index.query(moved, exact=exact)
    rms = float(np.sqrt(np.mean(found.distance**2)))
    iterations = 0
    converged = False
    for iterations in range(1, max_iterations + 1):  # noqa: B007 - returned
        centre = moved.mean(axis=0)
        diff = moved - found.points
        dist = found.distance
        unit = np.where(
            dist[:, None] > 1e-12,
            diff / np.maximum(dist, 1e-300)[:, None],
            index.normals[found.face],
        )
        arm = moved - centre
        jac = np.hstack([np.cross(arm, unit), unit])  # d(dist)/d(omega, delta)
        h = jac.T @ jac
        g = jac.T @ dist
        damp = lam * np.trace(h) / 6.0
        x = np.linalg.solve(h + damp * np.eye(6), -g)
        inc_r = Rotation.from_rotvec(x[:3]).as_matrix()
        step = Pose(inc_r, centre + x[3:] - inc_r @ centre)
        trial = step.compose(pose)
        trial_moved = trial.apply(p)
        trial_found = index.query(trial_moved, exact=exact)
        trial_rms = float(np.sqrt(np.mean(trial_found.distance**2)))
        if trial_rms <= rms:
            gain = rms - trial_rms
            pose, moved, found, rms = trial, trial_moved, trial_found, trial_rms
            lam = max(lam / 3.0, 1e-9)
            tiny = np.linalg.norm(x[:3]) < tol.icp_rotation and np.linalg.norm(x[3:]) < (
                tol.icp_translation
            )
            if tiny or gain <= tol.refine_relative * max(rms, 1e-12):
                converged = True
                break
        else:
            lam *= 10.0
            if lam > 1e6:
                # No step lowers the RMS any more: at the minimum to within rounding.
                converged = True
                break
    return pose, iterations, converged, rms


@dataclass(frozen=True)
class Hypothesis:
    """One sign hypothesis: its start, its ICP run and its score.

    Attributes
    ----------
    signs : (3,) float
      Axis signs, product +1.
    icp : IcpRun
      The ICP run from this hypothesis' principal-axis pose.
    score_mm : float
      Exact mean point-to-surface distance at the converged pose over ``score_points``
      scan vertices (the fixed-seed scoring subsample of `tol.score_subsample`, or every
      vertex), mm; or, when ``score_is_lower_bound``, a proven lower bound of it.
    score_is_lower_bound : bool
      True when the hypothesis was shown to lose by a lower bound alone (the exact mean
      was not needed to rank it).
    score_points : int
      How many scan vertices the score covers (all of them for a small scan, and for
      hypotheses the subsample could not separate; see `score_hypotheses`).
    """

    signs: tuple[float, float, float]
    icp: IcpRun
    score_mm: float
    score_is_lower_bound: bool
    score_points: int = 0

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "signs": list(self.signs),
            "iterations": self.icp.iterations,
            "polish_iterations": self.icp.polish_iterations,
            "converged": self.icp.converged,
            "subsample_mean_mm": self.icp.mean_distance_mm,
            "score_mm": self.score_mm,
            "score_is_lower_bound": self.score_is_lower_bound,
            "score_points": self.score_points,
            "pose": self.icp.pose.as_dict(),
        }


@dataclass(frozen=True)
class Registration:
    """Result of `register`.

    Attributes
    ----------
    pose : Pose
      Final pose, scan -> target.
    hypotheses : tuple of Hypothesis
      All four, in `SIGN_HYPOTHESES` order (empty when the pose was given).
    winner : int
      Index of the winning hypothesis (-1 when the pose was given).
    refine_iterations : int
      Gauss-Newton polish steps on the winner.
    mean_distance_mm : float
      Mean point-to-surface distance of all scan vertices at ``pose``, mm.
    seconds : float
      Wall time.
    closest : ClosestPoints or None
      The exact closest points of every scan vertex at ``pose`` (the final score's own
      query), so that the deviation need not query all vertices again; ``None`` when
      not computed.
    """

    pose: Pose
    hypotheses: tuple[Hypothesis, ...]
    winner: int
    refine_iterations: int
    mean_distance_mm: float
    seconds: float
    closest: ClosestPoints | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "pose": self.pose.as_dict(),
            "winner": self.winner,
            "refine_iterations": self.refine_iterations,
            "mean_distance_mm": self.mean_distance_mm,
            "seconds": self.seconds,
            "hypotheses": [h.as_dict() for h in self.hypotheses],
        }


def subsample(n: int, size: int, seed: int) -> NDArray[np.int64]:
    """A fixed-seed random subset of ``range(n)`` (all of it if ``n <= size``), sorted."""
    if n <= size:
        return np.arange(n, dtype=np.int64)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=size, replace=False)).astype(np.int64)


def score_hypotheses(
    scan_vertices: NDArray[np.float64],
    poses: list[Pose],
    index: TriangleIndex,
    score_ids: NDArray[np.int64],
    probe_ids: NDArray[np.int64],
    order: list[int] | None = None,
) -> tuple[list[tuple[float, bool, int]], int, dict[int, ClosestPoints]]:
    """Rank candidate poses by their mean point-to-surface distance.

    The score of a pose is the exact mean distance of the scan vertices ``score_ids``
    (a fixed-seed subsample, or every vertex). Candidates are visited in ``order``; once
    one has been scored, a later one is first bounded from the small ``probe_ids``
    subsample by the triangle inequality (a rigid motion keeps the distance ``rho`` from
    a scoring vertex to its nearest probe vertex, so ``d(vertex) >= d(probe) - rho``)
    and not scored if that lower bound already exceeds the best score.

    The winner is the lowest score. Rules that make the subsample ranking agree with
    the ranking over every vertex:

    * **tie**: scores within ``tol.hypothesis_tie_fraction`` of the best are equally
      good poses (a symmetry of the target); of those, the first candidate (in
      `SIGN_HYPOTHESES` order) wins, so that the choice does not hang on rounding;
    * **ambiguous**: a larger difference that is below ``tol.hypothesis_ambiguity_z``
      standard errors of the paired per-vertex difference is not trusted: the best and
      every such candidate are scored again on *every* vertex, and that decides.

    Parameters
    ----------
    scan_vertices : (n, 3) float
      Scan vertices, scan coordinates, mm.
    poses : list of Pose
      Candidate poses, scan -> target.
    index : TriangleIndex
      Target mesh.
    score_ids, probe_ids : (k,) int
      Scoring subsample and lower-bound probe (indices into ``scan_vertices``).
    order : list of int, optional
      Visiting order (best guess first); default the given order.

    Returns
    -------
    scores : list of (score_mm, is_lower_bound, vertices)
      Per candidate: the score (or its lower bound) and how many vertices it covers.
    winner : int
      Index of the winning candidate.
    found : dict of int -> ClosestPoints
      Every all-vertex query that was computed, by candidate.
    """
    sv = scan_vertices
    n = len(sv)
    points = sv[score_ids]
    m = len(points)
    use_probe = len(probe_ids) < m
    if use_probe:
        rho_, nearest_ = cKDTree(sv[probe_ids]).query(points, k=1, workers=-1)
        rho = np.asarray(rho_, dtype=np.float64)
        nearest = np.asarray(nearest_, dtype=np.int64)
    visit = list(range(len(poses))) if order is None else [int(i) for i in order]
    scores: dict[int, tuple[float, bool, int]] = {}
    distances: dict[int, NDArray[np.float64]] = {}
    found: dict[int, ClosestPoints] = {}
    best_score = np.inf
    for i in visit:
        if use_probe and np.isfinite(best_score):
            probe = index.query(poses[i].apply(sv[probe_ids]))
            bound = float(np.maximum(probe.distance[nearest] - rho, 0.0).mean())
            if bound > best_score:
                scores[i] = (bound, True, m)
                continue
        query = index.query(poses[i].apply(points))
        score = float(query.distance.mean())
        scores[i] = (score, False, m)
        distances[i] = query.distance
        if m == n:
            found[i] = query
        best_score = min(best_score, score)

    def rank(ids: list[int]) -> int:
        # Lowest score; among those tied with it, the first in candidate order.
        best = min(scores[i][0] for i in ids)
        return min(i for i in ids if scores[i][0] <= best * (1.0 + tol.hypothesis_tie_fraction))

    winner = rank(list(distances))
    if m < n:
        ambiguous = []
        for j in distances:
            gap = scores[j][0] - scores[winner][0]
            if j == winner or gap <= tol.hypothesis_tie_fraction * scores[winner][0]:
                continue
            spread = float(np.std(distances[j] - distances[winner])) / np.sqrt(m)
            if gap <= tol.hypothesis_ambiguity_z * spread:
                ambiguous.append(j)
        if ambiguous:
            logger.info("hypotheses %s are ambiguous on the subsample: scoring all", ambiguous)
            for k in [winner, *ambiguous]:
                found[k] = index.query(poses[k].apply(sv))
                scores[k] = (float(found[k].distance.mean()), False, n)
            winner = rank([winner, *ambiguous])
    return [scores[i] for i in range(len(poses))], winner, found


def register(
    scan_vertices: ArrayLike,
    scan_faces: ArrayLike,
    target_vertices: ArrayLike,
    target_faces: ArrayLike,
    index: TriangleIndex | None = None,
    seed: int = 0,
    icp_points: int = tol.icp_subsample,
    refine_points: int = tol.refine_subsample,
    score_points: int = tol.score_subsample,
) -> Registration:
    """Align a scan to its target: principal axes, four hypotheses, ICP, best of four.

    Parameters
    ----------
    scan_vertices : (n, 3) float
      Scan vertices, scan coordinates, mm.
    scan_faces : (f, 3) int
      Scan triangles (for the area-weighted principal frame).
    target_vertices : (v, 3) float
      Target vertices, mm.
    target_faces : (m, 3) int
      Target triangles.
    index : TriangleIndex, optional
      Prebuilt index of the target (built if not given).
    seed : int
      Seed of the ICP subsample.
    icp_points, refine_points, score_points : int
      Subsample sizes for the four ICP runs, for the polish of the winner and for
      ranking the hypotheses (pass at least the vertex count to rank on every vertex).

    Returns
    -------
    registration : Registration
    """
    began = time.perf_counter()
    sv = np.asanyarray(scan_vertices, dtype=np.float64)
    tv = np.asanyarray(target_vertices, dtype=np.float64)
    if index is None:
        index = TriangleIndex(tv, target_faces)
    cs, us, _ = principal_frame(sv, scan_faces)
    ct, ut, _ = principal_frame(tv, target_faces)
    sample_ids = subsample(len(sv), icp_points, seed)
    sample = sv[sample_ids]

    coarse_runs: list[IcpRun] = []
    for signs in SIGN_HYPOTHESES:
        r0 = ut @ np.diag(signs) @ us.T
        coarse_runs.append(icp_point_to_point(sample, index, Pose(r0, ct - r0 @ cs)))
    # The Gauss-Newton polish only matters for contenders: a hypothesis whose converged
    # point-to-point fit is more than `tol.polish_contender_ratio` times worse than the
    # best one keeps its point-to-point pose (it is still scored on all vertices).
    best_coarse = min(r.mean_distance_mm for r in coarse_runs)
    runs: list[IcpRun] = []
    for signs, coarse in zip(SIGN_HYPOTHESES, coarse_runs, strict=True):
        if coarse.mean_distance_mm <= tol.polish_contender_ratio * best_coarse:
            pose, steps, converged, _ = refine_pose(sample, index, coarse.pose, exact=False)
            mean = float(index.query(pose.apply(sample), exact=False).distance.mean())
        else:
            pose, steps, converged, mean = (
                coarse.pose,
                0,
                coarse.converged,
                coarse.mean_distance_mm,
            )
        run = IcpRun(coarse.start, pose, coarse.iterations, converged, mean, coarse.history, steps)
        logger.info(
            "hypothesis %s: %d ICP iterations + %d polish steps%s, subsample mean %.4f mm",
            signs,
            run.iterations,
            steps,
            "" if converged else " (not converged)",
            mean,
        )
        runs.append(run)

    # Rank the hypotheses by the exact mean distance over a fixed-seed scoring subsample
    # (every vertex if the scan is smaller), best ICP candidate first; see
    # `score_hypotheses` for the lower-bound pruning, the tie rule and the exact fallback.
    score_ids = subsample(len(sv), score_points, seed + 2)
    order = [int(i) for i in np.argsort([r.mean_distance_mm for r in runs], kind="stable")]
    scores, winner, found = score_hypotheses(
        sv, [r.pose for r in runs], index, score_ids, sample_ids, order
    )
    hypotheses = tuple(
        Hypothesis(SIGN_HYPOTHESES[i], runs[i], *scores[i]) for i in range(len(runs))
    )
    refine_sample = sv[subsample(len(sv), refine_points, seed + 1)]
    pose, refine_iterations, _, _ = refine_pose(
        refine_sample, index, runs[winner].pose, max_iterations=tol.final_refine_max_iterations
    )
    # Keep the polish only if the ranking criterion agrees: the polish lowers the RMS of
    # its own subsample, the winner was chosen by the mean over `score_ids` (or over every
    # vertex, when the exact fallback ran for it).
    winner_score, _, winner_points = scores[winner]
    polished: ClosestPoints | None
    if winner_points == len(sv):
        polished = index.query(pose.apply(sv))
        keep = float(polished.distance.mean()) <= winner_score
    else:
        keep = float(index.query(pose.apply(sv[score_ids])).distance.mean()) <= winner_score
        polished = index.query(pose.apply(sv)) if keep else None
    if not keep:
        pose = runs[winner].pose
        polished = found[winner] if winner in found else index.query(pose.apply(sv))
    assert polished is not None
    final = float(polished.distance.mean())
    seconds = time.perf_counter() - began
    logger.info(
        "registered: hypothesis %d wins, mean %.4f mm after %d polish steps (%.2f s)",
        winner,
        final,
        refine_iterations,
        seconds,
    )
    return Registration(pose, hypotheses, winner, refine_iterations, final, seconds, polished)


@dataclass(frozen=True)
class PoseCheck:
    """Outcome of the independent global pose search.

    Attributes
    ----------
    pose : Pose
      Best pose found by differential evolution (polished by L-BFGS-B).
    score_mm : float
      Mean point-to-surface distance of all scan vertices at ``pose``, mm.
    icp_score_mm : float
      The same for the ICP pose, mm.
    rotation_difference_deg : float
      Angle between the two rotations, degrees.
    translation_difference_mm : float
      Distance between the images of the scan centroid, mm.
    agrees : bool
      False when the global search found a pose meaningfully better than ICP's
      (``tol.verify_score_fraction``): ICP was caught in a local minimum. A search that
      ends *worse* than ICP is no evidence against it (``same_pose`` is then False).
    same_pose : bool
      Whether the two poses coincide within ``tol.verify_rotation`` and
      ``tol.verify_translation_fraction`` of the diagonal. Equal scores with different
      poses mean the target has a symmetry (a dome turns freely about its axis).
    evaluations : int
      Objective evaluations the search used.
    seconds : float
      Wall time.
    """

    pose: Pose
    score_mm: float
    icp_score_mm: float
    rotation_difference_deg: float
    translation_difference_mm: float
    agrees: bool
    same_pose: bool
    evaluations: int
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "pose": self.pose.as_dict(),
            "score_mm": self.score_mm,
            "icp_score_mm": self.icp_score_mm,
            "rotation_difference_deg": self.rotation_difference_deg,
            "translation_difference_mm": self.translation_difference_mm,
            "agrees": self.agrees,
            "same_pose": self.same_pose,
            "evaluations": self.evaluations,
            "seconds": self.seconds,
        }


def verify_pose(
    scan_vertices: ArrayLike,
    target_vertices: ArrayLike,
    index: TriangleIndex,
    icp_pose: Pose,
    seed: int = 0,
    points: int = 200,
    maxiter: int = 100,
    popsize: int = 15,
) -> PoseCheck:
    """Global search over the six pose parameters, independent of the ICP.

    Differential evolution searches a rotation vector in [-π, π]³ (every rotation is
    reachable) and a translation of the scan's centroid within ± a quarter of the
    target's diagonal around the target's vertex centroid, minimising the mean
    point-to-surface distance of a fixed scan subsample (the whole population in one
    vectorised query per generation). The best pose is then polished by scipy's
    trust-region least squares (finite-difference Jacobian) on the point-to-surface
    distances of a five times larger subsample. It uses no principal axes and no
    ICP, so it cannot share their failure modes. Both poses are finally scored on all
    scan vertices.

    Parameters
    ----------
    scan_vertices : (n, 3) float
      Scan vertices, mm.
    target_vertices : (v, 3) float
      Target vertices, mm.
    index : TriangleIndex
      Target mesh.
    icp_pose : Pose
      The pose to check.
    seed : int
      Seed of the subsamples and of the evolution.
    points, maxiter, popsize : int
      Subsample size and differential-evolution budget.

    Returns
    -------
    check : PoseCheck
    """
    began = time.perf_counter()
    sv = np.asanyarray(scan_vertices, dtype=np.float64)
    tv = np.asanyarray(target_vertices, dtype=np.float64)
    coarse = sv[subsample(len(sv), points, seed + 7)]
    fine = sv[subsample(len(sv), 5 * points, seed + 8)]
    cs = sv.mean(axis=0)
    centre = tv.mean(axis=0)
    diag = float(np.linalg.norm(tv.max(axis=0) - tv.min(axis=0)))
    reach = diag / 4.0
    evaluations = 0

    def pose_of(x: NDArray[np.float64]) -> Pose:
        r = Rotation.from_rotvec(x[:3]).as_matrix()
        return Pose(r, centre + x[3:] - r @ cs)

    def population(x: NDArray[np.float64]) -> NDArray[np.float64]:
        # Vectorised over the population: x is (6, S); one closest-point query for all.
        nonlocal evaluations
        xs = np.atleast_2d(np.asarray(x, dtype=np.float64).T)
        evaluations += len(xs)
        rots = Rotation.from_rotvec(xs[:, :3]).as_matrix()  # (S, 3, 3)
        moved = np.einsum("sij,nj->sni", rots, coarse - cs) + (centre + xs[:, 3:])[:, None]
        d = index.query(moved.reshape(-1, 3), exact=False).distance
        return np.asarray(d.reshape(len(xs), len(coarse)).mean(axis=1), dtype=np.float64)

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        nonlocal evaluations
        evaluations += 1
        return index.query(pose_of(x).apply(fine), exact=False).distance

    bounds = [(-np.pi, np.pi)] * 3 + [(-reach, reach)] * 3
    found = differential_evolution(
        population,
        bounds,
        seed=seed,
        maxiter=maxiter,
        popsize=popsize,
        tol=1e-10,
        polish=False,
        init="sobol",
        vectorized=True,
        updating="deferred",
        strategy="rand1bin",
        mutation=(0.5, 1.0),
        recombination=0.5,
    )
    polished = least_squares(
        residuals,
        np.asarray(found.x, dtype=np.float64),
        method="trf",
        x_scale="jac",
        diff_step=1e-7,
        xtol=1e-10,
        ftol=1e-10,
        max_nfev=200,
    )
    pose = pose_of(np.asarray(polished.x, dtype=np.float64))
    score = float(index.query(pose.apply(sv)).distance.mean())
    icp_score = float(index.query(icp_pose.apply(sv)).distance.mean())
    angle, shift = pose_difference(pose, icp_pose, sv)
    agrees = score >= icp_score * (1.0 - tol.verify_score_fraction)
    same = angle <= tol.verify_rotation and shift <= tol.verify_translation_fraction * diag
    seconds = time.perf_counter() - began
    if not agrees:
        logger.warning(
            "global pose search found a better pose than ICP: %.4f mm against %.4f mm",
            score,
            icp_score,
        )
    elif not same:
        logger.info(
            "global pose search ended %.2f° / %.3f mm from ICP at %.4f mm (ICP %.4f mm)",
            np.degrees(angle),
            shift,
            score,
            icp_score,
        )
    return PoseCheck(
        pose, score, icp_score, float(np.degrees(angle)), shift, agrees, same, evaluations, seconds
    )
