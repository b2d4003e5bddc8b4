"""
solver.py
---------

Sparse constrained Gauss–Newton (SQP) that makes a star-tuck tessellation developable
while its surface polygons stay rigid and on the target.

Each iteration solves the KKT system

    [[H, Jᵀ], [J, -eps I]] [dx; lam] = [-g; -C]

where ``C`` stacks the hard constraints (developability: angle sum 2 pi at interior
vertices; surface-polygon edge lengths; for the full perimeter, fold angle 0 on the
outline creases and a straight outline at boundary apexes; active fold-angle limits and
local non-intersection rows), ``J`` is their analytic sparse Jacobian, ``g`` and ``H``
are the gradient and Gauss–Newton Hessian of the target fit (normal component of the
distance from each surface corner to its closest point on the target) plus a small
proximal term, and the step is clamped to a fraction of the mean edge length.
Coordinates are normalised by the target's mean edge length inside the solve.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.sparse.linalg import splu

from pmt_lab.design.geometry import FloatArray, IntArray, corner_angles, fold_angles
from pmt_lab.design.tessellation import (
    APEX,
    FLAT_CLASSES,
    SURFACE,
    Tessellation,
)
from pmt_lab.design.tolerances import tol
from pmt_lab.errors import BadInputError, WorkFailedError

logger = logging.getLogger(__name__)

#: Expected fold-angle sign of each crease class (FOLD: valley +, mountain -).
CLASS_SIGN = np.array([-1.0, -1.0, 1.0, -1.0, 1.0, 0.0])


@dataclass(frozen=True)
class SolverOptions:
    """Options of :func:`solve`.

    Attributes
    ----------
    max_iterations
        Iteration limit; not converging within it is an error.
    stall_iterations
        Give up early when the hard residual is still above 1e-3 after this many
        iterations (a start that does not converge is not worth 80 iterations).
    fit_iterations
        Iterations that also improve the fit; after them only the restoration step is
        taken (Newton on the hard rows, quadratic convergence), so a fit that keeps
        pulling cannot hold the hard residual above round-off.
    step_clamp
        Largest coordinate change per iteration, in mean-edge units.
    fit_weight
        Weight of the target-fit objective (normal distance, mean-edge units).
    proximal
        Weight of the proximal term that keeps the KKT matrix regular; it only damps
        directions the fit does not see (sliding along the target, apexes).
    kkt_regularisation
        ``eps`` of the KKT matrix's lower-right block.
    max_fold_angle
        Fold-angle limit (rad) enforced as an active set; a fold that passed through
        ±180° (facets through each other) is pulled back to this limit too.
    full_perimeter
        Add fold angle 0 on the creases at boundary apexes and angle sum pi at them
        (the full perimeter: each boundary tuck flat with its apex on the straight
        outline, so outline segment length = target length); see
        :meth:`Problem.perimeter`.
    perimeter_steps
        Full perimeter from a start that does not meet its rows (the free-boundary
        solution): continuation in this many solves, the perimeter rows' goals moving
        linearly from their values at the start to 0 / pi (1: straight to them).
    apex_depth
        When set, a soft term pulls every apex to this depth behind its target vertex
        (along the target's vertex normal, mean-edge units). The developable states form
        a family; this picks the member whose tucks are as deep as the material budget
        allows (see :mod:`pmt_lab.design.frames`). ``None``: no depth term.
    depth_weight
        Weight of the apex-depth term.
    boundary_chain_ratio
        When set, a soft term moves each boundary apex (not held by developability) so
        that its outline segment corner -> apex -> corner has ``chord / length`` equal
        to this value (0 < value < 1): how deeply the boundary tucks fold, which sets
        the partial perimeter's rod fractions.
    """

    max_iterations: int = 80
    fit_iterations: int = 20
    stall_iterations: int = 25
    step_clamp: float = 0.05
    fit_weight: float = 1.0
    proximal: float = 1e-3
    kkt_regularisation: float = 1e-10
    max_fold_angle: float = np.radians(178.0)
    full_perimeter: bool = False
    perimeter_steps: int = 1
    apex_depth: float | None = None
    depth_weight: float = 1.0
    boundary_chain_ratio: float | None = None

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise BadInputError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if self.perimeter_steps < 1:
            raise BadInputError(f"perimeter_steps must be >= 1, got {self.perimeter_steps}")
        if not 0.0 < self.step_clamp <= 1.0:
            raise BadInputError(f"step_clamp must be in (0, 1], got {self.step_clamp}")
        if self.boundary_chain_ratio is not None and not 0.0 < self.boundary_chain_ratio < 1.0:
            raise BadInputError(
                f"boundary_chain_ratio must be in (0, 1), got {self.boundary_chain_ratio}"
            )
        if self.apex_depth is not None and not 0.0 < self.apex_depth <= 3.0:
            raise BadInputError(f"apex_depth must be in (0, 3] mean edges, got {self.apex_depth}")
        if not 0.0 < self.max_fold_angle <= np.pi:
            raise BadInputError(
                f"max_fold_angle must be in (0, 180] degrees, got {np.degrees(self.max_fold_angle)}"
            )


@dataclass
class SolveResult:
    """Outcome of :func:`solve`.

    Attributes
    ----------
    vertices : (n, 3) float
        Solved positions, mm.
    iterations
        Iterations used.
    developability_residual
        Max absolute angle-sum residual at interior vertices, rad.
    rigidity_residual
        Max relative surface-polygon edge-length error.
    perimeter_residual
        Max absolute residual of the full-perimeter rows, rad (0 when not used).
    fit_rms, fit_max
        RMS and max normal distance of surface corners from the target, mm.
    active_limits
        Number of fold-angle-limit / non-intersection rows active at the end.
    seconds
        Wall time.
    history
        Max absolute hard-constraint residual after each iteration.
    """

    vertices: FloatArray
    iterations: int
    developability_residual: float
    rigidity_residual: float
    perimeter_residual: float
    fit_rms: float
    fit_max: float
    active_limits: int
    seconds: float
    history: list[float] = field(default_factory=list)


class Problem:
    """Constraint rows and target fit of one tessellation, in normalised coordinates.

    Parameters
    ----------
    tess
        The tessellation (its initial vertices define the rest lengths).
    options
        Solver options.
    """

    def __init__(self, tess: Tessellation, options: SolverOptions) -> None:
        self.tess = tess
        self.options = options
        target = tess.target
        self.scale = target.mean_edge
        self.origin = target.vertices.mean(axis=0)
        topo = tess.topo
        self.faces = tess.faces
        self.n = len(tess.vertices)
        self.interior_vertices = np.flatnonzero(~topo.boundary_vertex)
        # surface-polygon edges keep their initial (shrunk target) lengths
        surf = tess.faces[tess.face_kind == SURFACE]
        pairs = np.concatenate([surf[:, [0, 1]], surf[:, [1, 2]], surf[:, [2, 0]]])
        self.rigid_edges = pairs
        x0 = self.normalise(tess.vertices)
        self.rest_sq = np.sum((x0[pairs[:, 0]] - x0[pairs[:, 1]]) ** 2, axis=1)
        interior_edges = np.flatnonzero(topo.interior_edge)
        self.creases = interior_edges
        self.crease_hinge = topo.hinge[interior_edges]
        self.crease_sign = CLASS_SIGN[tess.edge_class[interior_edges]]
        # truncated caps stay flat: n - 2 fold-0 rows per n-gon cap make it planar (the
        # last two and the cap centre's angle sum follow, so they would be redundant rows)
        spokes = np.flatnonzero(np.isin(tess.edge_class[interior_edges], FLAT_CLASSES))
        hub = np.where(
            tess.vertex_kind[self.crease_hinge[spokes, 0]] == APEX,
            self.crease_hinge[spokes, 0],
            self.crease_hinge[spokes, 1],
        )
        keep = []
        for centre in np.unique(hub).tolist():
            mine = spokes[hub == centre]
            keep.extend(mine[:-2].tolist())
        self.flat_creases = np.asarray(keep, dtype=np.int64)
        caps = np.unique(hub)
        self.interior_vertices = np.setdiff1d(self.interior_vertices, caps)
        # full perimeter: creases at boundary apexes and the boundary apexes themselves
        boundary_apex = topo.boundary_vertex & (tess.vertex_kind == APEX)
        self.boundary_apexes = np.flatnonzero(boundary_apex)
        at_apex = boundary_apex[self.crease_hinge[:, 0]] | boundary_apex[self.crease_hinge[:, 1]]
        self.perimeter_creases = np.flatnonzero(at_apex)
        self.active: set[int] = set()
        #: Subtracted from the perimeter rows (fold rows, then angle sums) while a
        #: continuation moves their goals; ``None`` once at the goals.
        self.perimeter_shift: FloatArray | None = None
        # the two outline neighbours of each boundary apex (ends of its outline segment)
        bedges = topo.edges[~topo.interior_edge]
        ends = []
        for apex in self.boundary_apexes.tolist():
            nb = bedges[(bedges == apex).any(axis=1)].reshape(-1)
            ends.append(nb[nb != apex])
        self.segment_ends = np.asarray(ends, dtype=np.int64).reshape(-1, 2)
        # target-fit candidates: the target faces around each corner's face
        self.corner_ids = tess.corners
        self.candidates = _candidate_faces(tess)
        self.target_tri = self.normalise(target.vertices)[target.faces]
        # apex-depth term: each apex's target vertex and normal
        from pmt_lab.design.geometry import vertex_normals

        self.apex_ids = np.flatnonzero(tess.vertex_kind == APEX)
        owner = tess.vertex_target[self.apex_ids]
        self.apex_base = self.normalise(target.vertices)[owner]
        self.apex_normal = vertex_normals(target.vertices, target.faces)[owner]

    def depth(self, x: FloatArray) -> FloatArray:
        """(a,) float: depth of each apex behind its target vertex, mean-edge units."""
        return np.asarray(
            np.einsum("ij,ij->i", self.apex_base - x[self.apex_ids], self.apex_normal)
        )

    def normalise(self, x: ArrayLike) -> FloatArray:
        """Map mm to normalised coordinates."""
        return np.asarray((np.asanyarray(x, dtype=np.float64) - self.origin) / self.scale)

    def denormalise(self, x: FloatArray) -> FloatArray:
        """Map normalised coordinates to mm."""
        return np.asarray(x * self.scale + self.origin)

    # --- constraint blocks: each returns residual (k,), and COO (rows, cols, vals) -------

    def developability(
        self, x: FloatArray, jacobian: bool = True
    ) -> tuple[FloatArray, tuple[IntArray, IntArray, FloatArray] | None]:
        """Angle-sum defect ``sum(angles) - 2 pi`` at every interior vertex."""
        return self._angle_sum(x, self.interior_vertices, 2.0 * np.pi, jacobian)

    def _angle_sum(
        self, x: FloatArray, vertex_ids: IntArray, goal: float, jacobian: bool
    ) -> tuple[FloatArray, tuple[IntArray, IntArray, FloatArray] | None]:
        angles, grad = corner_angles(x, self.faces, gradient=jacobian)
        row_of = np.full(self.n, -1, dtype=np.int64)
        row_of[vertex_ids] = np.arange(len(vertex_ids))
        sums = np.bincount(self.faces.reshape(-1), angles.reshape(-1), minlength=self.n)
        residual = np.asarray(sums[vertex_ids] - goal, dtype=np.float64)
        if not jacobian:
            return residual, None
        assert grad is not None
        rows_of_corner = row_of[self.faces]  # (m, 3): row of the corner's own vertex
        keep = rows_of_corner >= 0
        f_idx, k_idx = np.nonzero(keep)
        rows, cols, vals = [], [], []
        for j in range(3):
            target_vertex = self.faces[f_idx, (k_idx + j) % 3]
            g = grad[f_idx, k_idx, j]  # (c, 3)
            for d in range(3):
                rows.append(rows_of_corner[f_idx, k_idx])
                cols.append(3 * target_vertex + d)
                vals.append(g[:, d])
        return residual, (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))

    def rigidity(
        self, x: FloatArray, jacobian: bool = True
    ) -> tuple[FloatArray, tuple[IntArray, IntArray, FloatArray] | None]:
        """``(|x_a - x_b|² / L² - 1) / 2`` on every surface-polygon edge."""
        a, b = self.rigid_edges[:, 0], self.rigid_edges[:, 1]
        d = x[a] - x[b]
        residual = 0.5 * (np.sum(d * d, axis=1) / self.rest_sq - 1.0)
        if not jacobian:
            return residual, None
        g = d / self.rest_sq[:, None]
        k = np.arange(len(a))
        rows = np.concatenate([np.repeat(k, 3), np.repeat(k, 3)])
        cols = np.concatenate(
            [
                (3 * a[:, None] + np.arange(3)).reshape(-1),
                (3 * b[:, None] + np.arange(3)).reshape(-1),
            ]
        )
        vals = np.concatenate([g.reshape(-1), -g.reshape(-1)])
        return residual, (rows, cols, vals)

    def chain_goal(self, x: FloatArray, ratio: float) -> FloatArray:
        """(b, 3) float: where each boundary apex gives its segment ``chord/length = ratio``."""
        a = x[self.segment_ends[:, 0]]
        b = x[self.segment_ends[:, 1]]
        t = x[self.boundary_apexes]
        mid = 0.5 * (a + b)
        chord = b - a
        c = np.linalg.norm(chord, axis=1)
        off = t - mid
        off -= (np.einsum("ij,ij->i", off, chord) / c**2)[:, None] * chord
        u = off / np.maximum(np.linalg.norm(off, axis=1), tol.zero)[:, None]
        height = 0.5 * c * np.sqrt(1.0 / ratio**2 - 1.0)
        return np.asarray(mid + height[:, None] * u)

    def perimeter(
        self, x: FloatArray, jacobian: bool = True
    ) -> list[tuple[FloatArray, tuple[IntArray, IntArray, FloatArray] | None]]:
        """The full perimeter's rows: fold angle 0 on every crease at a boundary apex
        and angle sum pi at the apex.

        The fold rows make each boundary tuck planar; in that plane the angle sum pi
        puts the apex on the straight line through its two outline corners, so the
        outline segment corner -> apex -> corner is straight and as long in the flat
        pattern as in 3D (``l1 = lt``). Both rows keep a full-rank Jacobian at the
        solution; "apex on the line" + angle sum would not (the angle sum of a tuck whose
        apex is on the line is at its minimum pi there, so its gradient vanishes).
        """
        ids = self.perimeter_creases
        fold = self.fold_rows(x, ids, np.zeros(len(ids)), jacobian)
        straight = self._angle_sum(x, self.boundary_apexes, np.pi, jacobian)
        if self.perimeter_shift is not None:
            shift = self.perimeter_shift
            fold = (fold[0] - shift[: len(ids)], fold[1])
            straight = (straight[0] - shift[len(ids) :], straight[1])
        return [fold, straight]

    def fold_rows(
        self, x: FloatArray, crease_ids: IntArray, goal: FloatArray, jacobian: bool = True
    ) -> tuple[FloatArray, tuple[IntArray, IntArray, FloatArray] | None]:
        """``theta - goal`` on the given creases (indices into ``self.creases``).

        Angles are unwrapped towards each crease's expected sign first, so a fold that
        passed through ±180° reads beyond ±180° instead of jumping sign.
        """
        hinge = self.crease_hinge[crease_ids]
        theta, grad = fold_angles(x, hinge, gradient=jacobian)
        sign = self.crease_sign[crease_ids]
        wrapped = sign * theta < -0.5 * np.pi
        theta = theta + np.where(wrapped & (np.abs(goal) > 0.5 * np.pi), 2.0 * np.pi * sign, 0.0)
        residual = theta - goal
        if not jacobian:
            return residual, None
        assert grad is not None
        k = np.arange(len(crease_ids))
        rows = np.repeat(k, 12)
        cols = (3 * hinge[:, :, None] + np.arange(3)).reshape(-1)
        return residual, (rows, cols, grad.reshape(-1))

    def hard(self, x: FloatArray, jacobian: bool = True) -> tuple[FloatArray, sp.csr_matrix | None]:
        """Stack every hard constraint; returns ``C`` and the sparse ``J``."""
        blocks = [self.developability(x, jacobian), self.rigidity(x, jacobian)]
        if len(self.flat_creases):
            ids = self.flat_creases
            blocks.append(self.fold_rows(x, ids, np.zeros(len(ids)), jacobian))
        if self.options.full_perimeter:
            blocks.extend(self.perimeter(x, jacobian))
        if self.active:
            ids = np.asarray(sorted(self.active), dtype=np.int64)
            goal = self.crease_sign[ids] * self.options.max_fold_angle
            blocks.append(self.fold_rows(x, ids, goal, jacobian))
        residual = np.concatenate([b[0] for b in blocks])
        if not jacobian:
            return residual, None
        rows, cols, vals, offset = [], [], [], 0
        for res, coo in blocks:
            assert coo is not None
            rows.append(coo[0] + offset)
            cols.append(coo[1])
            vals.append(coo[2])
            offset += len(res)
        jac = sp.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(offset, 3 * self.n),
        ).tocsr()
        return residual, jac

    def update_active_set(self, x: FloatArray) -> int:
        """Activate fold-limit rows for creases past the limit or folded through ±180°."""
        theta, _ = fold_angles(x, self.crease_hinge)
        signed = self.crease_sign * theta
        through = signed < -0.5 * np.pi  # went past 180° and wrapped to the other sign
        beyond = signed > self.options.max_fold_angle
        new = set(np.flatnonzero(through | beyond).tolist()) - self.active
        if self.options.full_perimeter:
            new -= set(self.perimeter_creases.tolist())
        self.active |= new
        return len(new)

    def fit(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Normal distance of each surface corner from the target and the normals.

        Returns
        -------
        distance : (c,) float
            Signed normal distance, normalised units.
        normal : (c, 3) float
            Unit normal of the target at the closest point.
        """
        from trimesh.triangles import closest_point

        pts = x[self.corner_ids]
        cand = self.candidates  # (c, k)
        tri = self.target_tri[cand.reshape(-1)]
        rep = np.repeat(pts, cand.shape[1], axis=0)
        nearest = closest_point(tri, rep)  # type: ignore[no-untyped-call]
        cp = np.asarray(nearest).reshape(len(pts), cand.shape[1], 3)
        dist = np.linalg.norm(cp - pts[:, None, :], axis=2)
        best = np.argmin(dist, axis=1)
        idx = np.arange(len(pts))
        chosen = tri.reshape(len(pts), cand.shape[1], 3, 3)[idx, best]
        normal = np.cross(chosen[:, 1] - chosen[:, 0], chosen[:, 2] - chosen[:, 0])
        normal /= np.linalg.norm(normal, axis=1)[:, None]
        distance = np.einsum("ij,ij->i", pts - cp[idx, best], normal)
        return distance, normal


def _candidate_faces(tess: Tessellation) -> IntArray:
    """(c, k) int: target faces sharing a vertex with each corner's own face (padded)."""
    target = tess.target
    tf = target.faces
    vertex_faces: list[list[int]] = [[] for _ in range(len(target.vertices))]
    for f, tri in enumerate(tf.tolist()):
        for v in tri:
            vertex_faces[v].append(f)
    rings = [sorted({g for v in tri for g in vertex_faces[v]}) for tri in tf.tolist()]
    width = max(len(r) for r in rings)
    padded = np.asarray([r + [r[0]] * (width - len(r)) for r in rings], dtype=np.int64)
    return np.asarray(padded[tess.corner_face[tess.corners]])


def solve(
    tess: Tessellation, options: SolverOptions | None = None, start: ArrayLike | None = None
) -> SolveResult:
    """Solve a tessellation for developability with rigid surface polygons on the target.

    Parameters
    ----------
    tess
        The tessellation; its vertices are the start unless ``start`` is given.
    options
        Solver options.
    start : (n, 3) float, optional
        Start positions, mm.

    Returns
    -------
    result
        Solved state and residuals; raises :class:`WorkFailedError` when the hard
        constraints do not converge within ``max_iterations``.
    """
    options = options or SolverOptions()
    t0 = time.perf_counter()
    problem = Problem(tess, options)
    x = problem.normalise(tess.vertices if start is None else start)
    iterations = 0
    history: list[float] = []
    if options.full_perimeter and options.perimeter_steps > 1:
        # continuation: the perimeter rows' goals move from where the start is to 0 / pi
        begin = np.concatenate([r for r, _ in problem.perimeter(x, False)])
        for step in range(1, options.perimeter_steps):
            problem.perimeter_shift = (1.0 - step / options.perimeter_steps) * begin
            x, used, converged, part = _iterate(problem, x)
            iterations += used
            history += part
            if not converged:
                _fail(problem, x, f"perimeter continuation step {step}/{options.perimeter_steps}")
        problem.perimeter_shift = None
    x, used, converged, part = _iterate(problem, x)
    iterations += used
    history += part
    if not converged:
        _fail(problem, x, f"{options.max_iterations} iterations")
    dev, rig, perimeter = _residuals(problem, x)
    distance, _ = problem.fit(x)
    result = SolveResult(
        vertices=problem.denormalise(x),
        iterations=iterations,
        developability_residual=dev,
        rigidity_residual=rig,
        perimeter_residual=perimeter,
        fit_rms=float(np.sqrt(np.mean(distance**2)) * problem.scale),
        fit_max=float(np.max(np.abs(distance)) * problem.scale),
        active_limits=len(problem.active),
        seconds=time.perf_counter() - t0,
        history=history,
    )
    logger.info(
        "solved in %d iterations (%.2f s): developability %.2e rad, fit rms %.3f mm",
        result.iterations,
        result.seconds,
        result.developability_residual,
        result.fit_rms,
    )
    return result


def _residuals(problem: Problem, x: FloatArray) -> tuple[float, float, float]:
    """Max absolute developability (rad), rigidity and perimeter (rad) residuals."""
    dev, _ = problem.developability(x, jacobian=False)
    rig, _ = problem.rigidity(x, jacobian=False)
    perimeter = 0.0
    if problem.options.full_perimeter:
        rows = [r for r, _ in problem.perimeter(x, False)]
        perimeter = float(np.max(np.abs(np.concatenate([*rows, [0.0]]))))
    dev_max = float(np.max(np.abs(dev))) if len(dev) else 0.0
    return dev_max, float(np.max(np.abs(rig))), perimeter


def worst_stars(problem: Problem, x: FloatArray, count: int = 3) -> str:
    """The target vertices whose stars are furthest from developable, for a message.

    Each tessellation vertex with an angle-sum row belongs to a target vertex (its star
    or the polygon corner at it); the worst residual per target vertex is reported with
    the vertex's position (mm) and whether it is on the outline.
    """
    dev, _ = problem.developability(x, jacobian=False)
    if not len(dev):
        return "no interior stars"
    tess = problem.tess
    owner = tess.vertex_target[problem.interior_vertices]
    worst = np.zeros(len(tess.target.vertices))
    np.maximum.at(worst, owner, np.abs(dev))
    order = np.argsort(-worst)[:count]
    from pmt_lab.design.geometry import topology

    ttopo_boundary = topology(tess.target.faces, len(tess.target.vertices)).boundary_vertex
    parts = []
    for v in order.tolist():
        if worst[v] <= tol.constraint:
            break
        p = tess.target.vertices[v]
        where = "on the outline" if ttopo_boundary[v] else "inside"
        parts.append(
            f"target vertex {v} at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm ({where}): angle sum "
            f"off by {np.degrees(worst[v]):.2g}°"
        )
    return "; ".join(parts) if parts else "every star developable"


def _fail(problem: Problem, x: FloatArray, where: str) -> None:
    dev, rig, perimeter = _residuals(problem, x)
    raise WorkFailedError(
        f"solver did not converge in {where}: developability residual {dev:.3e} rad, "
        f"rigidity {rig:.3e}, perimeter {perimeter:.3e} rad; worst stars: "
        f"{worst_stars(problem, x)} (try a larger shrink, another apex offset or a coarser "
        "cell)"
    )


def _iterate(problem: Problem, x: FloatArray) -> tuple[FloatArray, int, bool, list[float]]:
    """Gauss–Newton iterations from ``x`` (normalised) until the hard rows are met.

    Returns
    -------
    x, iterations, converged, history
        Final state, iterations used, whether the hard rows were met, and the max
        absolute hard residual after each iteration.
    """
    options = problem.options
    n = 3 * problem.n
    corner_cols = (3 * problem.corner_ids[:, None] + np.arange(3)).reshape(-1)
    history: list[float] = []
    converged = False
    iteration = 0
    for iteration in range(1, options.max_iterations + 1):  # noqa: B007
        problem.update_active_set(x)
        c, jac = problem.hard(x)
        assert jac is not None
        distance, normal = problem.fit(x)
        # Gauss–Newton of 0.5 w sum (n . (x - cp))², plus the proximal term
        w = options.fit_weight
        grad = np.zeros(n)
        grad[corner_cols] = (w * distance[:, None] * normal).reshape(-1)
        blocks = w * normal[:, :, None] * normal[:, None, :]  # (c, 3, 3)
        rows = np.repeat(corner_cols.reshape(-1, 3), 3, axis=1).reshape(-1)
        cols = np.tile(corner_cols.reshape(-1, 3), (1, 3)).reshape(-1)
        if options.apex_depth is not None:
            # 0.5 w_d sum (depth - d*)², depth = nᵀ(v - t): gradient -w_d (depth - d*) n
            wd = options.depth_weight
            apex_cols = (3 * problem.apex_ids[:, None] + np.arange(3)).reshape(-1)
            excess = problem.depth(x) - options.apex_depth
            grad[apex_cols] = (-wd * excess[:, None] * problem.apex_normal).reshape(-1)
            an = problem.apex_normal
            blocks = np.concatenate([blocks, wd * an[:, :, None] * an[:, None, :]])
            rows = np.concatenate(
                [rows, np.repeat(apex_cols.reshape(-1, 3), 3, axis=1).reshape(-1)]
            )
            cols = np.concatenate([cols, np.tile(apex_cols.reshape(-1, 3), (1, 3)).reshape(-1)])
        if options.boundary_chain_ratio is not None and len(problem.boundary_apexes):
            # pull each boundary apex to the height over its chord's midpoint at which
            # chord / (|a t| + |t b|) is the requested ratio (goal fixed per iteration)
            goal = problem.chain_goal(x, options.boundary_chain_ratio)
            ids = problem.boundary_apexes
            b_cols = (3 * ids[:, None] + np.arange(3)).reshape(-1)
            grad[b_cols] += (options.fit_weight * (x[ids] - goal)).reshape(-1)
            rows = np.concatenate([rows, b_cols])
            cols = np.concatenate([cols, b_cols])
            eye = np.zeros((len(b_cols), 1, 1))
            eye[:] = options.fit_weight
            blocks = np.concatenate([blocks.reshape(-1), eye.reshape(-1)])
        hess = sp.coo_matrix((blocks.reshape(-1), (rows, cols)), shape=(n, n))
        hess = hess + options.proximal * sp.identity(n)
        k = jac.shape[0]
        kkt = sp.bmat(
            [[hess, jac.T], [jac, -options.kkt_regularisation * sp.identity(k)]], format="csc"
        )
        # Two right-hand sides on one factorisation: the restoration step (meet the
        # linearised hard rows at least cost) and the fit step (improve the objective
        # tangentially to them). Clamping them separately keeps a large fit step from
        # scaling down the restoration, which would let the hard residual drift.
        rhs = np.column_stack(
            [np.concatenate([np.zeros(n), -c]), np.concatenate([-grad, np.zeros(k)])]
        )
        try:
            sol = splu(kkt).solve(rhs)
        except RuntimeError as exc:  # singular factor
            raise WorkFailedError(
                f"solver: KKT system is singular at iteration {iteration}"
            ) from exc
        restore = sol[:n, 0].reshape(-1, 3)
        improve = sol[:n, 1].reshape(-1, 3)
        if not (np.all(np.isfinite(restore)) and np.all(np.isfinite(improve))):
            raise WorkFailedError(f"solver: non-finite step at iteration {iteration}")
        for part in (restore, improve):
            largest = float(np.max(np.abs(part)))
            if largest > options.step_clamp:
                part *= options.step_clamp / largest
        if iteration > options.fit_iterations:
            improve[:] = 0.0
        step = restore + improve
        biggest = float(np.max(np.abs(step)))
        x = x + step
        residual, _ = problem.hard(x, jacobian=False)
        worst = float(np.max(np.abs(residual)))
        history.append(worst)
        logger.debug("iteration %d: |C|inf = %.3e, |dx|inf = %.3e", iteration, worst, biggest)
        if not np.isfinite(worst):
            raise WorkFailedError(f"solver: residual became non-finite at iteration {iteration}")
        if iteration >= options.stall_iterations and worst > 1e-3:
            break
        if worst <= tol.constraint and biggest <= tol.step:
            converged = True
            break
        if worst <= tol.constraint and (
            iteration > options.fit_iterations or biggest <= 1e3 * tol.step
        ):
            # hard rows met and the soft fit has settled (or its budget is spent)
            converged = True
            break
    converged = converged or bool(history and history[-1] <= tol.constraint)
    return x, iteration, converged, history


__all__ = ["CLASS_SIGN", "Problem", "SolveResult", "SolverOptions", "solve", "worst_stars"]
