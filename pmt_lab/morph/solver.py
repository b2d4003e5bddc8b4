"""
solver.py
---------

The film model (mesh + materials + shrinkage) and its static equilibrium.

Continuation in shrinkage: the rest ratios go from 1 (as exposed) to ``r`` and ``s`` in
adaptive increments, each started from the secant through the last two equilibria (stiff
rods cannot rotate out of plane within one linearisation from flat). Each increment runs
Newton's method on the exact sparse Hessian with the film's rigid motion held by six
coordinates: pure Newton where the Hessian is positive definite (pivot signs of a
symmetric LU), the smallest diagonal shift that makes it so where it is not, and an
Armijo backtracking line search. The last increment stops only when the largest vertex
move of a full Newton correction *and* the largest gradient entry are both below their
tolerances.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from pmt_lab.errors import WorkFailedError
from pmt_lab.morph import energy as en
from pmt_lab.morph.linear import SymmetricSystem
from pmt_lab.morph.material import MaterialModel
from pmt_lab.morph.mesh import (
    FilmMesh,
    FloatArray,
    IntArray,
    boundary_edges,
    hinges,
    open_face_edges,
)

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: Kept for callers of the old names: the material model owns the paper values.
FilmMaterials = MaterialModel


@dataclass
class SolverOptions:
    """Solver settings.

    Attributes
    ----------
    steps
        Continuation increments from as-exposed to dried at the start; an increment
        solved in half of ``step_iterations`` grows the next by 1.5 (up to
        ``max_increment``), one that did not converge halves it (down to
        ``min_increment``).
    step_iterations
        Newton iterations per intermediate increment.
    step_tolerance
        Intermediate increments stop at this multiple of ``xtol`` and ``gtol``.
    min_increment, max_increment
        Bounds of the shrinkage increment (fraction of the whole shrinkage).
    check_steps
        After a converged solve, take this many further Newton steps with zero
        tolerances and report how far they move the shape (``SolveReport.check_move``);
        the converged shape is returned. 0: no check.
    max_iterations
        Newton iterations allowed in the last increment.
    xtol
        Displacement tolerance (largest vertex move of a step), mm.
    gtol
        Gradient tolerance (largest force entry), N.
    max_move
        Largest vertex move of one Newton step, in mean membrane edge lengths (a trust
        region: a long step can fold soft membrane through itself).
    linear_solver
        Factorisation of the Newton systems: ``auto`` (CHOLMOD when cvxopt is
        installed, else SuperLU), ``cholmod`` or ``superlu`` (:mod:`.linear`).
    """

    steps: int = 8
    step_iterations: int = 15
    step_tolerance: float = 100.0
    min_increment: float = 1.0 / 64.0
    max_increment: float = 0.25
    check_steps: int = 0
    max_iterations: int = 200
    xtol: float = 1e-5
    gtol: float = 1e-4
    max_move: float = 0.3
    linear_solver: str = "auto"


@dataclass
class SolveReport:
    """What the solve did and where it ended.

    Attributes
    ----------
    energy
        Final elastic energy, N·mm.
    iterations
        Newton iterations over all increments.
    residual
        Largest gradient entry at the end, N.
    last_step
        Largest vertex displacement of the last Newton step, mm.
    converged
        Both tolerances met in the last increment.
    max_rod_strain
        Largest absolute principal strain of a rod triangle relative to its rest shape.
    membrane_stretch
        (min, max) principal stretch of membrane triangles relative to rest.
    seconds
        Wall time, s.
    vertices, faces
        Mesh size.
    history
        (increment, iteration, energy, residual) per accepted Newton step.
    check_move
        Largest vertex move over ``SolverOptions.check_steps`` further Newton steps from
        the converged shape, mm (None: not checked).
    check_seconds
        (wall, CPU) seconds of that check, not included in ``seconds``.
    """

    energy: float
    iterations: int
    residual: float
    last_step: float
    converged: bool
    max_rod_strain: float
    membrane_stretch: tuple[float, float]
    seconds: float
    vertices: int
    faces: int
    history: list[tuple[int, int, float, float]] = field(default_factory=list, repr=False)
    check_move: float | None = None
    check_seconds: tuple[float, float] = (0.0, 0.0)
    linear_solver: str = ""


#: Fraction of the rod modulus a fibre triangle keeps across its rod (shear, width).
#: Rod strips are one constant-strain triangle across, which locks in in-plane bending
#: (17× too stiff at 1.0 mm rod edges, 32× at 1.5 mm, against beam theory); carrying the
#: modulus along the rod as a fibre and only this fraction isotropically brings the
#: strip to 3–4× over 0.4–1.5 mm edges with the axial stiffness exact.
ROD_TRANSVERSE_FRACTION = 0.05


def rod_fibres(mesh: FilmMesh) -> tuple[IntArray, FloatArray]:
    """Rod triangles on a rod's edge and their rod direction.

    A rod triangle with an edge on the rod's boundary (next to membrane or the film's
    edge) takes that edge's direction (the longest, if several); rod triangles inside
    a junction carry no fibre and stay isotropic.

    Returns
    -------
    faces : (f,) int
        Fibre triangles.
    direction : (f, 2) float
        Unit fibre direction, flat frame.
    """
    rod_faces = np.flatnonzero(mesh.rod)
    faces = mesh.faces[rod_faces]
    # an edge of a rod triangle on the rod's boundary: no second rod triangle shares it
    on_boundary = open_face_edges(faces)
    vec = mesh.vertices[np.roll(faces, -1, axis=1)] - mesh.vertices[faces]  # (r, 3, 2)
    length = np.where(on_boundary, np.linalg.norm(vec, axis=2), -1.0)
    fibre = np.flatnonzero(on_boundary.any(axis=1))
    d = vec[fibre, np.argmax(length[fibre], axis=1)]
    return rod_faces[fibre], d / np.linalg.norm(d, axis=1)[:, None]


def _hinge_arm(
    flat: FloatArray, faces: IntArray, hinge: IntArray, hinge_faces: IntArray
) -> FloatArray:
    """Distance between the two faces' centroids across each hinge, measured
    perpendicular to the hinge edge in the flat film, mm, shape (e,): a curvature
    ``κ`` across the hinge bends it by ``θ ≈ κ ·`` this arm."""
    p = flat[faces]
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    length = np.linalg.norm(flat[hinge[:, 1]] - flat[hinge[:, 0]], axis=1)
    # each wing's centroid lies a third of its altitude 2A/|e| from the edge
    return np.asarray(2.0 * (area[hinge_faces[:, 0]] + area[hinge_faces[:, 1]]) / (3.0 * length))


class FilmModel:
    """A patterned film: mesh, materials, and its energy at a shrinkage level.

    Parameters
    ----------
    mesh
        Conforming flat mesh (swollen frame, mm).
    materials
        Ratios, thickness, moduli and effective parameters
        (:class:`~pmt_lab.morph.material.MaterialModel`; default: the paper's).
    """

    def __init__(self, mesh: FilmMesh, materials: MaterialModel | None = None) -> None:
        self.mesh = mesh
        self.materials = m = materials or MaterialModel()
        self.hinge, self.hinge_faces = hinges(mesh.faces)
        self.fibre_faces, self.fibre_direction = rod_fibres(mesh)
        self.fibre_triangles = mesh.faces[self.fibre_faces]
        rod_modulus = m.rod_modulus * m.rod_width_factor
        # bending sees the membrane's modulus, stretching its relaxed prestress
        self.bending_modulus = np.where(mesh.rod, rod_modulus, m.membrane_modulus)
        self.modulus = np.where(mesh.rod, rod_modulus, m.membrane_modulus * m.membrane_relaxation)
        # fibre triangles carry the rod modulus along the rod, a fraction across it
        self.modulus[self.fibre_faces] *= ROD_TRANSVERSE_FRACTION
        self.bending_modulus[self.fibre_faces] *= ROD_TRANSVERSE_FRACTION
        self.fibre_modulus = np.full(
            len(self.fibre_faces), (1.0 - ROD_TRANSVERSE_FRACTION) * rod_modulus
        )
        # through-thickness bias: rest angles on the hinges between two rod triangles
        both_rod = mesh.rod[self.hinge_faces].all(axis=1)
        self.bias_hinges = (
            np.flatnonzero(both_rod) if m.rod_rest_curvature != 0.0 else np.zeros(0, np.int64)
        )
        self._bias_arm = _hinge_arm(mesh.vertices, mesh.faces, self.hinge, self.hinge_faces)[
            self.bias_hinges
        ]
        self.final_ratio = np.where(mesh.rod, m.rod_ratio, m.membrane_ratio)
        self.assembler = en.Assembler(len(mesh.vertices), [mesh.faces, self.hinge])
        self.boundary = np.unique(boundary_edges(mesh.faces))
        self._t = -1.0
        self.set_shrinkage(1.0)

    def set_shrinkage(self, t: float) -> None:
        """Set the continuation level: 0 as exposed, 1 dried."""
        if t == self._t:
            return
        self._t = t
        m = self.materials
        ratio = 1.0 - t * (1.0 - self.final_ratio)
        thickness = m.thickness * m.swelling * ratio
        self.rest = en.stretch_rest(
            self.mesh.vertices, self.mesh.faces, ratio, thickness, self.modulus
        )
        plate = en.plate_stiffness(self.bending_modulus, thickness)
        self.stiffness = en.hinge_stiffness(
            self.mesh.vertices, self.mesh.faces, self.hinge, self.hinge_faces, plate
        )
        self.gauss = en.gauss_weights(self.mesh.vertices, self.mesh.faces, plate, self.boundary)
        f = self.fibre_faces
        self.fibre = en.fibre_rest(
            self.mesh.vertices,
            self.fibre_triangles,
            self.fibre_direction,
            ratio[f],
            thickness[f],
            self.fibre_modulus,
        )
        # rest angle of a rest curvature: curvature times the centroid-to-centroid
        # distance across the hinge, both in the rest (shrunk) frame; the hinge angle is
        # negative where the film curls toward +z
        b = self.bias_hinges
        self.rest_angle = -t * m.rod_rest_curvature * ratio[self.hinge_faces[b, 0]] * self._bias_arm

    def _bias(
        self, x: FloatArray, hessian: bool
    ) -> tuple[float, FloatArray | None, FloatArray | None]:
        """The rest-angle part of the rod hinges: ``Σ k (θ − θ0)² − Σ k θ²`` over the
        bias hinges, i.e. ``Σ k (θ0² − 2 θ0 θ)``, with per-hinge gradient and Hessian."""
        b = self.bias_hinges
        if len(b) == 0:
            return 0.0, None, None
        k = self.stiffness[b]
        theta0 = self.rest_angle
        theta, grad, hess = en.dihedral_derivatives(x, self.hinge[b], hessian)
        energy = float(np.sum(k * (theta0**2 - 2.0 * theta0 * theta)))
        w = -2.0 * k * theta0
        return energy, w[:, None] * grad, None if hess is None else w[:, None, None] * hess

    def energy(self, x: FloatArray) -> float:
        """Total energy at positions ``x`` (n, 3), N·mm."""
        e1, _, _ = en.stretch_energy(x, self.mesh.faces, self.rest, hessian=False)
        e2, _, _ = en.bend_energy(x, self.hinge, self.stiffness, hessian=False, grad_needed=False)
        e3, _, _ = en.gauss_energy(x, self.mesh.faces, self.gauss, hessian=False, grad_needed=False)
        e4, _, _ = en.fibre_energy(x, self.fibre_triangles, self.fibre, False)
        e5 = 0.0
        if len(self.bias_hinges):
            theta = en.dihedral(x, self.hinge[self.bias_hinges])
            k, theta0 = self.stiffness[self.bias_hinges], self.rest_angle
            e5 = float(np.sum(k * (theta0**2 - 2.0 * theta0 * theta)))
        return e1 + e2 + e3 + e4 + e5

    def element_derivatives(
        self, x: FloatArray, hessian: bool = True
    ) -> tuple[float, list[FloatArray], list[FloatArray]]:
        """Energy and per-element gradient and Hessian blocks, one entry per element
        list of :attr:`assembler` (faces (m, 9), hinges (e, 12); Hessians (·, k, k))."""
        e1, g1, h1 = en.stretch_energy(x, self.mesh.faces, self.rest, hessian=hessian)
        e2, g2, h2 = en.bend_energy(x, self.hinge, self.stiffness, hessian=hessian)
        e3, g3, h3 = en.gauss_energy(x, self.mesh.faces, self.gauss, hessian=hessian)
        e4, g4, h4 = en.fibre_energy(x, self.fibre_triangles, self.fibre, hessian)
        e5, g5, h5 = self._bias(x, hessian)
        g1 += g3
        g1[self.fibre_faces] += g4
        if g5 is not None:
            g2[self.bias_hinges] += g5
        if not hessian:
            return e1 + e2 + e3 + e4 + e5, [g1, g2], []
        assert h1 is not None and h2 is not None and h3 is not None and h4 is not None
        h1 += h3
        h1[self.fibre_faces] += h4
        if h5 is not None:
            h2[self.bias_hinges] += h5
        return e1 + e2 + e3 + e4 + e5, [g1, g2], [h1, h2]

    def gradient(self, x: FloatArray) -> tuple[float, FloatArray]:
        """Energy and gradient (3n,)."""
        energy, grads, _ = self.element_derivatives(x, hessian=False)
        return energy, self.assembler.gradient(grads)

    def derivatives(self, x: FloatArray) -> tuple[float, FloatArray, sp.csr_matrix]:
        """Energy, gradient (3n,) and exact sparse Hessian (3n, 3n)."""
        energy, grads, hess = self.element_derivatives(x)
        return energy, self.assembler.gradient(grads), self.assembler.hessian(hess)

    def stretches(self, x: FloatArray) -> FloatArray:
        """Principal stretches per triangle relative to rest, (m, 2)."""
        return en.principal_stretches(x, self.mesh.faces, self.rest)


#: Armijo sufficient-decrease constant of the line search.
ARMIJO = 1e-4
#: Backtracking halvings before a direction is given up.
LINE_SEARCH_STEPS = 30
#: Relative energy resolution: decreases below ``ENERGY_RESOLUTION * E`` are rounding
#: noise (sums of ~10⁴ element energies, rods ~10 N·mm each near their rest shape), so
#: there the line search asks for a smaller residual instead of a lower energy.
ENERGY_RESOLUTION = 1e-11
#: Smallest non-zero diagonal shift ``λ`` of ``H + λ diag|H|`` (below it: pure Newton,
#: ``λ = 0``) and the most increases per step.
MIN_SHIFT = 1e-10
MAX_SHIFTS = 30


def gauge_dofs(x: FloatArray) -> IntArray:
    """Six coordinates that fix the film's rigid motion, shape (6,).

    The energy is invariant under rigid motions, so the Hessian is singular (and, away
    from equilibrium, indefinite along rotations). Holding all of a central vertex
    ``a``, the two coordinates of the farthest vertex ``b`` across the line ``ab``,
    and the coordinate of a third vertex ``c`` along the normal of ``abc`` removes
    exactly those six motions: every shape still has a rigidly moved copy that meets
    the six values, and the gradient along the held coordinates vanishes with the rest
    at equilibrium (forces and torques of an isolated body sum to zero).
    """
    p = np.asanyarray(x, dtype=np.float64)
    a = int(np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1)))
    b = int(np.argmax(np.linalg.norm(p - p[a], axis=1)))
    u = p[b] - p[a]
    c = int(np.argmax(np.linalg.norm(np.cross(u, p - p[a]), axis=1)))
    normal = np.cross(u, p[c] - p[a])
    axis_b = int(np.argmax(np.abs(u)))
    held_b = [3 * b + k for k in range(3) if k != axis_b]
    return np.array([3 * a, 3 * a + 1, 3 * a + 2, *held_b, 3 * c + int(np.argmax(np.abs(normal)))])


@dataclass
class NewtonStats:
    """Counters of one :func:`newton` run.

    Attributes
    ----------
    exact, shifted
        Steps with the exact Hessian and with a diagonally shifted one.
    factorisations
        Sparse factorisations.
    backtracks
        Line-search halvings.
    """

    exact: int = 0
    shifted: int = 0
    factorisations: int = 0
    backtracks: int = 0


def newton(
    model: FilmModel,
    x: FloatArray,
    max_iterations: int,
    xtol: float,
    gtol: float,
    history: list[tuple[int, int, float, float]] | None = None,
    increment: int = 0,
    max_move: float = np.inf,
    stats: NewtonStats | None = None,
    system: SymmetricSystem | None = None,
) -> tuple[FloatArray, int, float, float, bool]:
    """Newton's method with a line search from ``x``.

    The film's rigid motion is held by six coordinates (:func:`gauge_dofs`), so the
    Hessian of a stable equilibrium is positive definite. Each iteration solves
    ``(H + λ diag|H|) d = −g`` with the exact sparse Hessian ``H``: ``λ = 0`` (pure
    Newton, quadratic convergence) whenever ``H`` is positive definite — tested by the
    pivot signs of its symmetric factorisation — and otherwise the smallest ``λ`` of a
    ×10 ladder that makes it so (an indefinite model steps toward saddles such as the
    flat state). ``λ`` is relaxed ×100 after an easy step, ×10 after a hard one. The
    step is scaled so that no vertex moves more than ``max_move``, then backtracked by
    halves until the energy falls by the Armijo fraction of the predicted decrease;
    where that decrease is below the energy's rounding resolution the step must lower
    the residual instead. A shifted full step that the energy would take further
    (negative curvature nearby) is doubled while the energy keeps falling, within
    ``max_move``.

    Parameters
    ----------
    model
        The film at its current shrinkage.
    x : (n, 3) float
        Start, mm.
    max_iterations
        Newton steps allowed.
    xtol
        Displacement tolerance: the largest vertex move of the last Newton correction
        (the full step ``d``, an estimate of the distance to the equilibrium), mm.
    gtol
        Gradient tolerance: the largest force entry, N.
    history
        Appended with (increment, iteration, energy, residual) per accepted step.
    increment
        Continuation increment, for ``history``.
    max_move
        Largest vertex move of one step, mm.
    stats
        Incremented with step and factorisation counts.
    system
        The Newton systems of ``model``'s pattern (:class:`.linear.SymmetricSystem`),
        reused across calls; default: a new one (``auto`` backend).

    A state whose residual is below ``gtol`` and whose own full Newton correction moves
    no vertex more than ``xtol`` is converged, whatever the line search then does with
    that correction (it is returned as it is).

    Returns
    -------
    x, iterations, residual, last_step, converged
        Positions (n, 3), accepted steps, largest gradient entry (N), largest vertex
        move of the last Newton correction (mm), whether both tolerances were met.
    """
    n = len(x)
    count = stats if stats is not None else NewtonStats()
    held = gauge_dofs(x)
    asm = model.assembler
    if system is None:
        system = SymmetricSystem(asm.indptr, asm.cols)
    system.hold(held)
    energy, grads, blocks = model.element_derivatives(x)
    grad = asm.gradient(grads)
    residual = float(np.abs(grad).max())
    last = np.inf
    its = 0
    shift = 0.0
    relax = 100.0
    for _ in range(max_iterations):
        if residual < gtol and last < xtol:
            return x, its, residual, last, True
        rhs = -grad
        rhs[held] = 0.0
        hess = system.gauged(asm.hessian_data(blocks))
        # try a smaller shift than last time (pure Newton once it is tiny)
        shift = shift / relax if shift > relax * MIN_SHIFT else 0.0
        factor = system.factor(hess, shift)
        count.factorisations += 1
        relax = 100.0
        for _attempt in range(MAX_SHIFTS):
            if factor.positive_definite:
                break
            # indefinite: the Newton model has no minimum (it would step to a saddle)
            shift = max(10.0 * shift, MIN_SHIFT)
            factor = system.factor(hess, shift)
            count.factorisations += 1
            relax = 10.0
        if not factor.positive_definite:
            # the backend's own verdict at every shift: ask the other one once
            factor = system.factor(hess, shift, other=True)
            count.factorisations += 1
        if not factor.positive_definite:
            break
        d = factor.solve(rhs).reshape(n, 3)
        slope = float(-rhs @ d.reshape(-1))
        move = float(np.linalg.norm(d, axis=1).max())
        # this state meets both tolerances by its own Newton correction: it is converged
        # whatever the step from it does (below the tolerances, the line search's
        # decisions are rounding noise, and they differ between machines and backends)
        near = shift == 0.0 and residual < gtol and move < xtol
        if not np.isfinite(move) or slope >= 0.0:
            if near:
                return x, its, residual, move, True
            break
        alpha = min(1.0, max_move / move) if move > 0 else 1.0
        noise = ENERGY_RESOLUTION * max(abs(energy), 1e-300)
        accepted = False
        for _ls in range(LINE_SEARCH_STEPS):
            trial = x + alpha * d
            # a trial step may collapse a triangle: its energy is inf and it is rejected
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                e_new = model.energy(trial)
            if np.isfinite(e_new):
                if e_new <= energy + ARMIJO * alpha * slope:
                    accepted = True
                elif -alpha * slope < noise and e_new <= energy + noise:
                    # below the energy's resolution: a smaller residual decides
                    _, g_new = model.gradient(trial)
                    accepted = float(np.abs(g_new).max()) < residual
            if accepted:
                break
            alpha *= 0.5
            count.backtracks += 1
        if near and not (accepted and alpha == 1.0):
            return x, its, residual, move, True
        if not accepted:
            # nothing lowers the energy along a descent direction: a numerical floor
            break
        if shift > 0.0 and alpha == 1.0:
            # a shifted model (negative curvature nearby) under-predicts how far the
            # energy keeps falling: extend the step while it does, within the trust region
            while 2.0 * alpha * move <= max_move:
                longer = x + 2.0 * alpha * d
                with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                    e_longer = model.energy(longer)
                if not (np.isfinite(e_longer) and e_longer < e_new):
                    break
                trial, e_new, alpha = longer, e_longer, 2.0 * alpha
        logger.debug(
            "newton %d.%d: E %.9g, residual %.2e N, move %.2e mm, step %.3g, shift %.1e",
            increment,
            its,
            energy,
            residual,
            move,
            alpha,
            shift,
        )
        x = trial
        its += 1
        if shift == 0.0:
            count.exact += 1
        else:
            count.shifted += 1
        if alpha < 1.0:
            # the quadratic model was not trusted: keep more shift for the next step
            shift = max(4.0 * shift, MIN_SHIFT)
            relax = 10.0
        last = move if alpha == 1.0 else (alpha * move if alpha > 1.0 else np.inf)
        energy, grads, blocks = model.element_derivatives(x)
        grad = model.assembler.gradient(grads)
        residual = float(np.abs(grad).max())
        if history is not None:
            history.append((increment, its, energy, residual))
    converged = residual < gtol and last < xtol
    return x, its, residual, last, converged


def membrane_edge(mesh: FilmMesh) -> float:
    """Mean edge length of the membrane triangles (all triangles if none), mm: the
    trust-region unit (rod strips are a fraction of a millimetre across, so the mean
    over all edges would tie the step to the rod width)."""
    faces = mesh.faces[~mesh.rod] if (~mesh.rod).any() else mesh.faces
    p = mesh.vertices[faces]
    return float(np.mean(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2)))


def level_with_flat(x: FloatArray, flat: FloatArray) -> FloatArray:
    """The shape moved rigidly onto its flat film (least squares, Kabsch).

    The solver holds six coordinates (:func:`gauge_dofs`), which leaves the dried film
    in an arbitrary tilt; this puts it back where it lay flat, as on the bench (the
    scanner looks down +z).

    Parameters
    ----------
    x : (n, 3) float
        Shape, mm.
    flat : (n, 2) float
        Flat positions, mm (z = 0).

    Returns
    -------
    (n, 3) float
        The same shape, rotated and translated, mm.
    """
    p = np.asanyarray(x, dtype=np.float64)
    q = np.column_stack([flat, np.zeros(len(flat))])
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    u, _, vt = np.linalg.svd((p - pc).T @ (q - qc))
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    rotation = u @ np.diag([1.0, 1.0, d]) @ vt
    return np.asarray((p - pc) @ rotation + qc)


def _predict(
    model: FilmModel,
    x: FloatArray,
    level: float,
    target: float,
    previous: tuple[float, FloatArray] | None,
) -> FloatArray:
    """Start of the next increment: the secant through the last two equilibria,
    extrapolated to ``target`` when that lowers the energy (else the last shape)."""
    if previous is None or level <= previous[0]:
        return x
    guess = x + (target - level) / (level - previous[0]) * (x - previous[1])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        e_guess = model.energy(guess)
    e_last = model.energy(x)
    logger.debug("predictor: E %.6g from the secant, %.6g from the last shape", e_guess, e_last)
    return guess if np.isfinite(e_guess) and e_guess < e_last else x


def solve(
    model: FilmModel,
    seed_z: FloatArray | None = None,
    options: SolverOptions | None = None,
    progress: Progress | None = None,
) -> tuple[FloatArray, SolveReport]:
    """Shrink the film from flat to dried and find its equilibrium.

    Parameters
    ----------
    model
        The film.
    seed_z : (n,) float, optional
        Initial out-of-plane imperfection, mm: the symmetry-breaking bias whose sign
        picks the branch (the flat state is a stationary point).
    options
        Solver settings.
    progress
        Called with one line per increment.

    Returns
    -------
    x : (n, 3) float
        Dried shape, mm.
    report
        Energy, iterations, residual, strains, timing.
    """
    # SuperLU's BLAS calls are small; OpenBLAS threads would spin between them on the
    # core the compiled element kernels need (measured: 2-ring dome/full 70 -> 62 s)
    with threadpool_limits(limits=1, user_api="blas"):
        return _solve(model, seed_z, options or SolverOptions(), progress)


def _solve(
    model: FilmModel,
    seed_z: FloatArray | None,
    opts: SolverOptions,
    progress: Progress | None,
) -> tuple[FloatArray, SolveReport]:
    start = time.perf_counter()
    system = SymmetricSystem(
        model.assembler.indptr, model.assembler.cols, backend=opts.linear_solver
    )
    flat = model.mesh.vertices
    n = len(flat)
    x = np.column_stack([flat, np.zeros(n) if seed_z is None else np.asarray(seed_z)])
    edge = membrane_edge(model.mesh)
    history: list[tuple[int, int, float, float]] = []
    stats = NewtonStats()
    total = 0
    residual = last = np.inf
    converged = False
    level, dt = 0.0, 1.0 / opts.steps
    previous: tuple[float, FloatArray] | None = None  # (level, shape) one increment back
    k = 0
    while level < 1.0:
        k += 1
        target = min(1.0, level + dt)
        if target > 1.0 - 0.25 * dt:  # no sliver of an increment at the end
            target = 1.0
        final = target == 1.0
        model.set_shrinkage(target)
        start_x = _predict(model, x, level, target, previous)
        its_max = opts.max_iterations if final else opts.step_iterations
        gtol = opts.gtol if final else opts.step_tolerance * opts.gtol
        xtol = opts.xtol if final else opts.step_tolerance * opts.xtol
        x_new, its, residual, last, converged = newton(
            model,
            start_x,
            its_max,
            xtol,
            gtol,
            history,
            k,
            opts.max_move * edge,
            stats,
            system,
        )
        total += its
        previous = (level, x)
        x, level = x_new, target
        if progress:
            progress(
                f"shrinkage {level:.0%} (increment {k}): {its} Newton steps, "
                f"residual {residual:.2e} N"
            )
        # adapt the increment to how hard this one was
        if converged and its <= opts.step_iterations // 2:
            dt = min(opts.max_increment, 1.5 * dt)
        elif not converged:
            dt = max(opts.min_increment, 0.5 * dt)
    if not np.all(np.isfinite(x)):
        raise WorkFailedError("morph solver diverged (non-finite positions)")
    x = level_with_flat(x, flat)
    logger.debug("morph solver: %s", stats)
    seconds = time.perf_counter() - start
    check_move = None
    check_start = time.perf_counter(), time.process_time()
    if converged and opts.check_steps > 0:
        # convergence is demonstrated, not assumed: more steps must not move the shape
        moved, *_ = newton(
            model,
            x,
            opts.check_steps,
            0.0,
            0.0,
            max_move=opts.max_move * edge,
            system=system,
        )
        check_move = float(np.linalg.norm(moved - x, axis=1).max())
    check_seconds = (
        time.perf_counter() - check_start[0],
        time.process_time() - check_start[1],
    )
    energy = model.energy(x)
    lam = model.stretches(x)
    rod = model.mesh.rod
    max_rod = float(np.abs(lam[rod] - 1.0).max()) if rod.any() else 0.0
    mem = lam[~rod]
    stretch = (float(mem.min()), float(mem.max())) if len(mem) else (1.0, 1.0)
    report = SolveReport(
        energy=energy,
        iterations=total,
        residual=float(residual),
        last_step=float(last),
        converged=bool(converged),
        max_rod_strain=max_rod,
        membrane_stretch=stretch,
        seconds=seconds,
        vertices=n,
        faces=len(model.mesh.faces),
        history=history,
        check_move=check_move,
        check_seconds=check_seconds,
        linear_solver=system.backend,
    )
    logger.info(
        "morph: E %.6g N·mm, %d iterations, residual %.2e N, %s in %.1f s",
        energy,
        total,
        residual,
        "converged" if converged else "NOT converged",
        report.seconds,
    )
    return x, report
