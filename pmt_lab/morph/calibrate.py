"""
calibrate.py
------------

Fit the forward model's uncertain parameters to scanned coupons (least squares).

Each coupon of the coupon plate (:mod:`pmt_lab.design.coupons`) is meshed once from its
part of the exposed bitmap; its dried shape is the forward model's equilibrium at the
parameters ``p`` (:class:`~pmt_lab.morph.material.MaterialModel` fields). The scan of a
coupon is a cloud of points on its upper side (the scanner looks down +z of the scan,
the side away from the LCD). The residual of a scan point is its signed distance to the
predicted surface after a rigid motion of the scan; the fit minimises

    Σ_coupons Σ_points d(R_c q + t_c, S_c(p))²

over ``p`` and one pose ``(R_c, t_c)`` per coupon, by Gauss–Newton: the columns of the
Jacobian for ``p`` are forward differences of re-solved equilibria (each warm-started by
Newton from the current one), the pose columns are analytic (``n`` for a translation,
``q × n`` for a small rotation). The parameters' covariance is ``s² (JᵀJ)⁻¹`` restricted
to ``p`` (the poses marginalised), ``s²`` the residual variance — honest when the
residuals are scanner noise, inflated when the model cannot reproduce a coupon.

Which parameters: the shapes see ratios of stiffnesses only (no load but the film's own
shrinkage), so a softer membrane and stiffer rods are the same film; the fit takes the
membrane's prestress relaxation (tension against rod stiffness) and the rods' rest
curvature (through-thickness bias), and keeps the rod width factor and the moduli at
the values given (:data:`FITTED`).

Core code: no simulator, no CLI, no database.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmt_lab.errors import BadInputError, WorkFailedError
from pmt_lab.morph.material import MaterialModel
from pmt_lab.morph.mesh import FilmMesh, bitmap_regions, conforming_mesh
from pmt_lab.morph.solver import FilmModel, SolverOptions, level_with_flat, newton, solve

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]
FloatArray = NDArray[np.float64]

#: Parameters the coupon fit determines, with their forward-difference steps.
FITTED = ("membrane_relaxation", "rod_rest_curvature")
FD_STEP = {"membrane_relaxation": 0.02, "rod_rest_curvature": 0.0005, "rod_width_factor": 0.02}
#: Membrane / rod edge of the coupons' meshes, mm (the coupons are 4–16 mm across).
COUPON_RESOLUTION = (1.6, 1.0)
#: Scan points used per coupon in the fit (a seeded subsample; all count for the residual).
FIT_POINTS = 1500
#: Gauss–Newton iterations and the stop: every parameter step below this fraction of
#: its standard deviation.
MAX_ITERATIONS = 10
STEP_TOLERANCE = 0.02
#: Membrane relaxations the fit may start from (besides the start model's).
START_RELAXATION = (0.75, 0.5)
#: Rest curvature the fit starts from when the start model has none, and the others it
#: tries from the best relaxation, 1/mm.
START_CURVATURE = 0.001
START_CURVATURES = (-0.004, 0.004, 0.008)
#: A scan whose points lie further than this from the fitted surface on average is not
#: this coupon (wrong file, wrong side up), mm.
MISMATCH_MM = 1.0
#: ... or when more than this fraction of its points lies more than ``OUTSIDE_MM``
#: beyond the fitted coupon's edge (a matching scan: scanner noise at the rim only).
MISMATCH_OUTSIDE = 0.05
OUTSIDE_MM = 0.5


@contextmanager
def single_thread() -> Iterator[None]:
    """The compiled kernels on one thread: coupons are a few hundred triangles, where
    thread start-up and a shared machine's contention cost more than they save
    (measured 7.8 s against 0.9 s for one strip at load 10 on 2 cores); results do
    not depend on the thread count."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


@dataclass
class CouponShape:
    """A coupon ready for the forward model.

    Attributes
    ----------
    name
        Coupon name (``strip-1`` …).
    mesh
        Its flat mesh (crop frame, mm), the same for every parameter value.
    """

    name: str
    mesh: FilmMesh
    _x: FloatArray | None = field(default=None, repr=False)

    @classmethod
    def from_bitmap(
        cls,
        name: str,
        bitmap: ArrayLike,
        pixel_pitch_mm: float,
        outline_mm: ArrayLike,
        resolution: tuple[float, float] = COUPON_RESOLUTION,
    ) -> CouponShape:
        """Mesh a coupon from its part of the exposure bitmap (seen from above) and its
        outline in that crop's frame (mm)."""
        from shapely.geometry import Polygon

        from pmt_lab.morph import _clip

        outline = Polygon(np.asanyarray(outline_mm, dtype=np.float64))
        rods = _clip(bitmap_regions(np.asanyarray(bitmap, dtype=bool), pixel_pitch_mm), outline)
        return cls(name, conforming_mesh(outline, rods, *resolution))

    def solve(self, material: MaterialModel, warm: bool = True) -> FloatArray:
        """Dried shape (n, 3) mm at ``material``, levelled onto the flat film: by
        continuation from flat the first time, then by Newton from the last shape.

        Raises
        ------
        WorkFailedError
            The equilibrium was not found (the message names the coupon).
        """
        model = FilmModel(self.mesh, material)
        if warm and self._x is not None:
            x, _, residual, _, ok = newton(
                model, self._x.copy(), 100, 1e-6, 1e-5, max_move=0.3 * self.mesh.edge_length
            )
            if ok:
                return np.asarray(level_with_flat(x, self.mesh.vertices))
            logger.info("%s: warm start failed (residual %.1e N), continuing", self.name, residual)
        v = self.mesh.vertices
        c = v.mean(axis=0)
        r2 = np.sum((v - c) ** 2, axis=1)
        radius = float(np.sqrt(r2.max()))
        # a shallow cap toward +z, the side a rest curvature > 0 curls to
        seed = 0.005 * radius * (1.0 - r2 / radius**2)
        x, report = solve(model, seed, SolverOptions(xtol=1e-6, gtol=1e-5))
        if not report.converged:
            raise WorkFailedError(
                f"coupon {self.name}: the forward model did not converge at "
                f"{_describe(material)} (residual {report.residual:.1e} N)"
            )
        self._x = np.asarray(x)
        return np.asarray(x)

    def remember(self, x: FloatArray) -> None:
        """Use ``x`` as the next warm start."""
        self._x = np.asarray(x)


def _describe(material: MaterialModel, names: Sequence[str] = FITTED) -> str:
    return ", ".join(f"{n} {getattr(material, n):.4g}" for n in names)


@dataclass
class _Scan:
    name: str
    points: FloatArray  # (k, 3) all points
    fit: FloatArray  # (f, 3) the fit's subsample
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))

    def placed(self, points: FloatArray) -> FloatArray:
        return np.asarray(points @ self.rotation.T + self.translation)


def signed_distance(
    points: FloatArray, vertices: FloatArray, faces: NDArray[np.int64]
) -> tuple[FloatArray, FloatArray]:
    """Signed distance (n,) of points to a mesh along its face normals, and the normals
    (n, 3) used."""
    r, normal, _ = _distances(points, vertices, faces)
    return r, normal


def _distances(
    points: FloatArray, vertices: FloatArray, faces: NDArray[np.int64]
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Signed distances, normals, and whether each point's closest point lies inside a
    face (False: on the film's edge, where the distance also measures how far the
    prediction's outline is from the scan's and the point is left out of the fit)."""
    from pmt_lab.evaluation.closest import closest_points

    closest, _, face = closest_points(points, vertices, faces)
    tri = vertices[faces[face]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    d = points - closest
    r = np.einsum("ij,ij->i", d, normal)
    tangential = np.linalg.norm(d - r[:, None] * normal, axis=1)
    inside = tangential < 1e-6 + 1e-6 * np.abs(r)
    if inside.sum() < max(10, len(r) // 2):
        # most points off the prediction's edge: not this coupon's scan, or far from
        # its pose; count them all (the mismatch check then names the coupon)
        inside[:] = True
    return r, normal, inside


def _beyond_outline(points: FloatArray, vertices: FloatArray, faces: NDArray[np.int64]) -> float:
    """Fraction of points whose closest point on the mesh lies more than
    :data:`OUTSIDE_MM` away along the surface (beyond its edge)."""
    from pmt_lab.evaluation.closest import closest_points

    closest, _, face = closest_points(points, vertices, faces)
    tri = vertices[faces[face]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    d = points - closest
    tangential = np.linalg.norm(d - np.einsum("ij,ij->i", d, normal)[:, None] * normal, axis=1)
    return float(np.mean(tangential > OUTSIDE_MM))


def _rodrigues(w: FloatArray) -> FloatArray:
    angle = float(np.linalg.norm(w))
    if angle < 1e-15:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.asarray(np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx)


def _initial_pose(scan: _Scan, vertices: FloatArray, faces: NDArray[np.int64]) -> None:
    """Centre the scan on the prediction and turn it about z (the view axis is kept:
    the scan's +z is the side away from the LCD) to the best of several in-plane
    angles, each refined by point-to-point ICP in plan."""
    q = scan.fit
    qc = q.mean(axis=0)
    # the scan samples the surface evenly in plan: compare with the prediction's
    # centroid weighted by each triangle's area in plan
    tri = vertices[faces]
    d1, d2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    plan = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    centre = (plan[:, None] * tri.mean(axis=1)).sum(axis=0) / plan.sum()

    def axis_angle(p: FloatArray) -> float:
        xy = p[:, :2] - p[:, :2].mean(axis=0)
        w, v = np.linalg.eigh(xy.T @ xy)
        return float(np.arctan2(v[1, 1], v[0, 1]))

    base = axis_angle(vertices) - axis_angle(q)
    best = (np.inf, np.eye(3), np.zeros(3))
    for extra in np.arange(12) * np.pi / 6:
        a = base + extra
        rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
        scan.rotation, scan.translation = rot, centre - rot @ qc
        for _ in range(10):
            rms = _pose_step(scan, vertices, faces)
        if rms < best[0]:
            best = (rms, scan.rotation.copy(), scan.translation.copy())
    scan.rotation, scan.translation = best[1], best[2]
    for _ in range(40):  # point-to-point ICP converges linearly: polish the winner
        _pose_step(scan, vertices, faces)


#: Pose unknowns per coupon in the joint fit: the height of the scan. The scan's z is the
#: view direction and the coupon lies flat under the scanner, as the model's shape is
#: levelled onto its flat film (a free 3-D rotation could stand a flat scan on a buckled
#: prediction's flank); the in-plane position and turn are found once, before the fit
#: (:func:`_initial_pose`): on a nearly flat coupon they slide the scan along the surface
#: and change nothing, which would leave them undetermined in the joint fit.
POSE = 1


def _pose_step(scan: _Scan, vertices: FloatArray, faces: NDArray[np.int64]) -> float:
    """One point-to-point ICP step of the in-plane turn and the translation (2-D
    Procrustes in plan, mean height): unlike a point-to-plane step it also pulls points
    that lie beyond the prediction's edge back over it, so a flat coupon cannot slide
    off its scan. Returns the rms point distance before the step, mm."""
    from pmt_lab.evaluation.closest import closest_points

    placed = scan.placed(scan.fit)
    closest, distance, _ = closest_points(placed, vertices, faces)
    pc, cc = placed[:, :2].mean(axis=0), closest[:, :2].mean(axis=0)
    h = (placed[:, :2] - pc).T @ (closest[:, :2] - cc)
    u, _, vt = np.linalg.svd(h)
    rot2 = vt.T @ u.T
    if np.linalg.det(rot2) < 0:
        vt[1] *= -1
        rot2 = vt.T @ u.T
    rot = np.eye(3)
    rot[:2, :2] = rot2
    shift = np.zeros(3)
    shift[:2] = cc - rot2 @ pc
    shift[2] = float(np.mean(closest[:, 2] - placed[:, 2]))
    scan.rotation = rot @ scan.rotation
    scan.translation = rot @ scan.translation + shift
    return float(np.sqrt(np.mean(distance**2)))


def _apply_pose(scan: _Scan, delta: FloatArray) -> None:
    """Apply a pose change: (turn about z, tx, ty, tz), or (tz,) alone."""
    if len(delta) == 1:
        scan.translation = scan.translation + np.array([0.0, 0.0, delta[0]])
        return
    rot = _rodrigues(np.array([0.0, 0.0, delta[0]]))
    scan.rotation = rot @ scan.rotation
    scan.translation = rot @ scan.translation + delta[1:]


@dataclass
class CouponResidual:
    """How well the fitted model reproduces one coupon.

    Attributes
    ----------
    coupon
        Coupon name.
    mean_deviation_mm
        Mean absolute distance of the scan's points from the fitted prediction, mm.
    rms_deviation_mm
        Their root mean square, mm.
    points
        Scan points compared.
    paper_mean_deviation_mm
        The same mean for the starting model (before the fit), mm.
    """

    coupon: str
    mean_deviation_mm: float
    rms_deviation_mm: float
    points: int
    paper_mean_deviation_mm: float


@dataclass
class CalibrationFit:
    """Result of :func:`fit_material`.

    Attributes
    ----------
    material
        The starting model with the fitted parameters replaced.
    parameters
        ``{name: {"value", "sd", "unit"}}`` for every fitted parameter.
    covariance : (p, p) float
        Covariance of the fitted parameters (order of ``parameters``).
    residuals
        Per coupon.
    iterations
        Gauss–Newton iterations.
    sigma_mm
        Residual standard deviation of all scan points, mm.
    seconds
        Wall time, s.
    shapes
        Fitted prediction per coupon: (vertices, faces) with the scan placed on it
        (placed scan points (k, 3)), for plots.
    """

    material: MaterialModel
    parameters: dict[str, dict[str, Any]]
    covariance: FloatArray
    residuals: list[CouponResidual]
    iterations: int
    sigma_mm: float
    seconds: float
    shapes: dict[str, tuple[FloatArray, NDArray[np.int64], FloatArray]] = field(repr=False)


def fit_material(
    coupons: Sequence[CouponShape],
    scans: dict[str, ArrayLike],
    start: MaterialModel | None = None,
    parameters: Sequence[str] = FITTED,
    *,
    seed: int = 0,
    progress: Progress | None = None,
) -> CalibrationFit:
    """Fit ``parameters`` of the material model to the coupons' scans.

    Parameters
    ----------
    coupons
        The coupons (meshed from the exposed bitmap).
    scans
        Scan points (k, 3) mm per coupon name, each in its own frame with +z toward
        the scanner (the side away from the LCD).
    start
        Starting model; its other fields stay as they are (default: the paper's).
    parameters
        Fields to fit (default :data:`FITTED`).
    seed
        Seed of the points' subsample.
    progress
        Called with one-line progress messages.

    Returns
    -------
    CalibrationFit

    Raises
    ------
    BadInputError
        A coupon has no scan, a scan has too few points, or a scan does not match its
        coupon (mean distance above :data:`MISMATCH_MM` after the fit).
    WorkFailedError
        The forward model did not converge on a coupon.
    """
    began = time.perf_counter()
    say = progress or (lambda message: None)
    material = start or MaterialModel()
    names = list(parameters)
    for n in names:
        if n not in FD_STEP:
            raise BadInputError(f"cannot fit {n!r}: fittable parameters are {', '.join(FD_STEP)}")
    if not coupons:
        raise BadInputError("no coupons to fit")
    rng = np.random.default_rng(seed)
    data: list[_Scan] = []
    for c in coupons:
        if c.name not in scans:
            raise BadInputError(f"coupon {c.name}: no scan")
        pts = np.asanyarray(scans[c.name], dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 50 or not np.isfinite(pts).all():
            raise BadInputError(
                f"coupon {c.name}: the scan needs at least 50 finite 3-D points, got shape "
                f"{pts.shape}"
            )
        pick = rng.choice(len(pts), min(FIT_POINTS, len(pts)), replace=False)
        data.append(_Scan(c.name, pts, pts[np.sort(pick)]))
    with single_thread():
        return _fit(coupons, data, material, names, say, began)


def _fit(
    coupons: Sequence[CouponShape],
    data: list[_Scan],
    material: MaterialModel,
    names: list[str],
    say: Progress,
    began: float,
) -> CalibrationFit:
    units = MaterialModel.units()
    # A strip's rod buckles under a stiff membrane and only curls under a relaxed one:
    # the shapes change branch between those, so the fit starts from the best of a few
    # relaxations (each solved by continuation), not from the start model alone.
    if "rod_rest_curvature" in names and material.rod_rest_curvature == 0.0:
        # zero rest curvature is the mirror-symmetric point, where a flat strip can be
        # an unstable equilibrium: start just off it
        material = material.with_values(rod_rest_curvature=START_CURVATURE)
    best: tuple[float, MaterialModel, list[FloatArray], list[_Scan]] | None = None
    paper: list[float] = []

    def consider(candidate: MaterialModel, first: bool) -> None:
        nonlocal best, paper
        try:
            xs = [c.solve(candidate, warm=False) for c in coupons]
        except WorkFailedError:
            if first:
                raise
            return
        poses = [_Scan(s.name, s.points, s.fit) for s in data]
        for c, s, x in zip(coupons, poses, xs, strict=True):
            _initial_pose(s, x, c.mesh.faces)
        means = [
            float(np.mean(np.abs(signed_distance(s.placed(s.points), x, c.mesh.faces)[0])))
            for c, s, x in zip(coupons, poses, xs, strict=True)
        ]
        if first:
            paper = means
        total = float(np.sum(np.square(means)))
        say(f"start {_describe(candidate, names)}: rms of coupon means {np.sqrt(total):.3f} mm")
        if best is None or total < best[0]:
            best = (total, candidate, xs, poses)

    consider(material, True)
    # then the curvature, from the best relaxation: the strips' misfit is not convex
    # in it near zero (a flat strip is the mirror-symmetric point)
    for name, grid in (
        ("membrane_relaxation", START_RELAXATION),
        ("rod_rest_curvature", START_CURVATURES),
    ):
        if name not in names:
            continue
        assert best is not None
        centre = best[1]
        for v in grid:
            if abs(v - getattr(centre, name)) > 1e-12:
                consider(centre.with_values(**{name: v}), False)
    assert best is not None
    _, material, shapes, data = best
    for c, x in zip(coupons, shapes, strict=True):
        c.remember(x)
    say("start: " + ", ".join(f"{c.name} {m:.3f} mm" for c, m in zip(coupons, paper, strict=True)))
    p = np.array([getattr(material, n) for n in names], dtype=np.float64)
    n_pose = POSE * len(coupons)
    npar = len(names)

    def cost(xs: list[FloatArray], poses: list[_Scan]) -> float:
        """Sum of squared distances of the points inside the prediction (per coupon its
        mean times its point count, so that a point moving onto the edge does not lower
        the cost by itself)."""
        total = 0.0
        for c, s, x in zip(coupons, poses, xs, strict=True):
            r, _, inside = _distances(s.placed(s.fit), x, c.mesh.faces)
            total += float(np.mean(r[inside] ** 2)) * len(r)
        return total

    current = cost(shapes, data)
    lam = 1e-3
    cov = np.full((npar, npar), np.nan)
    sigma = np.nan
    iterations = 0
    for iterations in range(1, MAX_ITERATIONS + 1):
        rows_r, rows_j = [], []
        for k, (c, s, x) in enumerate(zip(coupons, data, shapes, strict=True)):
            r, normal, inside = _distances(s.placed(s.fit), x, c.mesh.faces)
            placed = s.placed(s.fit)[inside]
            r, normal = r[inside], normal[inside]
            j = np.zeros((len(r), npar + n_pose))
            for i, n in enumerate(names):
                h = FD_STEP[n]
                xh = c.solve(material.with_values(**{n: p[i] + h}))
                c.remember(x)
                j[:, i] = (signed_distance(placed, xh, c.mesh.faces)[0] - r) / h
            j[:, npar + k] = normal[:, 2]
            rows_r.append(r)
            rows_j.append(j)
        r_all, j_all = np.concatenate(rows_r), np.vstack(rows_j)
        # columns scaled to unit norm; a pose that slides a flat coupon along itself
        # changes nothing (a near-zero column): its scale is floored so that the damped
        # step stays bounded there
        scale = np.linalg.norm(j_all, axis=0)
        scale = np.maximum(scale, 1e-3 * scale.max())
        js = j_all / scale
        jtj, jtr = js.T @ js, js.T @ r_all
        dof = max(1, len(r_all) - npar - n_pose)
        sigma = float(np.sqrt(np.sum(r_all**2) / dof))
        cov = (sigma**2 * np.linalg.pinv(jtj) / np.outer(scale, scale))[:npar, :npar]
        sd = np.sqrt(np.abs(np.diag(cov)))
        accepted = False
        for _ in range(8):  # Levenberg–Marquardt: damp until the cost falls
            delta = -np.linalg.solve(jtj + lam * np.eye(len(jtj)), jtr) / scale
            trial = _bounded(material, names, p + delta[:npar])
            poses = [_Scan(s.name, s.points, s.fit, s.rotation, s.translation) for s in data]
            for k, s in enumerate(poses):
                _apply_pose(s, delta[npar + POSE * k : npar + POSE * (k + 1)])
            try:
                xs = [c.solve(trial) for c in coupons]
            except WorkFailedError as exc:
                logger.debug("trial failed: %s", exc)
                lam *= 4.0
                continue
            new = cost(xs, poses)
            logger.debug(
                "trial %s: cost %.6g (now %.6g), lambda %.1e",
                _describe(trial, names),
                new,
                current,
                lam,
            )
            if new < current:
                accepted = True
                step = np.array([getattr(trial, n) for n in names]) - p
                material, p, data, shapes = trial, p + step, poses, xs
                for c, s, x in zip(coupons, data, shapes, strict=True):
                    c.remember(x)
                    for _ in range(10):  # the in-plane pose follows the new shape
                        _pose_step(s, x, c.mesh.faces)
                current = min(new, cost(shapes, data))
                lam = max(lam / 3.0, 1e-7)
                break
            lam *= 4.0
        say(
            f"iteration {iterations}: "
            + ", ".join(f"{n} {v:.5g} ± {e:.2g}" for n, v, e in zip(names, p, sd, strict=True))
            + f", residual {sigma:.4f} mm"
        )
        if not accepted or np.all(np.abs(step) <= STEP_TOLERANCE * np.maximum(sd, 1e-12)):
            break
    residuals = []
    plots = {}
    for c, s, x, before in zip(coupons, data, shapes, paper, strict=True):
        for _ in range(3):
            _pose_step(s, x, c.mesh.faces)
        placed = s.placed(s.points)
        r, _ = signed_distance(placed, x, c.mesh.faces)
        mean = float(np.mean(np.abs(r)))
        beyond = _beyond_outline(placed, x, c.mesh.faces)
        if mean > MISMATCH_MM or beyond > MISMATCH_OUTSIDE:
            raise BadInputError(
                f"coupon {c.name}: its scan does not match the coupon (mean distance "
                f"{mean:.2f} mm from the best fitted shape, {100 * beyond:.0f} % of its points "
                f"more than {OUTSIDE_MM:g} mm beyond the coupon's edge; allowed "
                f"{MISMATCH_MM:g} mm and {100 * MISMATCH_OUTSIDE:.0f} %): wrong file, another "
                "coupon's scan, or scanned upside down"
            )
        residuals.append(
            CouponResidual(c.name, mean, float(np.sqrt(np.mean(r**2))), len(r), before)
        )
        plots[c.name] = (x, c.mesh.faces, placed)
    sd = np.sqrt(np.diag(cov))
    params = {
        n: {"value": float(v), "sd": float(e), "unit": units.get(n, "1")}
        for n, v, e in zip(names, p, sd, strict=True)
    }
    return CalibrationFit(
        material,
        params,
        cov,
        residuals,
        iterations,
        sigma,
        time.perf_counter() - began,
        plots,
    )


def _bounded(material: MaterialModel, names: list[str], values: FloatArray) -> MaterialModel:
    """The model with ``values``, each held inside its field's allowed range."""
    fields = MaterialModel.model_fields
    kept = {}
    for n, v in zip(names, values, strict=True):
        low, high = -np.inf, np.inf
        for item in fields[n].metadata:
            for attr in ("gt", "ge"):
                if getattr(item, attr, None) is not None:
                    low = float(getattr(item, attr))
            if getattr(item, "le", None) is not None:
                high = float(item.le)
        span = high - low if np.isfinite(high - low) else 1.0
        kept[n] = float(np.clip(v, low + 1e-6 * span, high - 1e-6 * span))
    return material.with_values(**kept)
