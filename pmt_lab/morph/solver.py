"""
solver.py
---------

The film model (mesh + materials + shrinkage) and its static equilibrium.

Continuation in shrinkage: the rest ratios go from 1 (as exposed) to ``r`` and ``s`` in
``steps`` increments, each solved from the previous one (stiff rods cannot rotate out of
plane within one linearisation from flat). Each increment runs damped Newton
(Levenberg–Marquardt) on the exact sparse Hessian: solve ``(H + λ diag H) d = −g`` by
sparse LU, accept the step when the energy drops (then ``λ /= 4``), else ``λ *= 8``.
The last increment stops only when the largest vertex displacement of a step *and* the
largest gradient entry are both below their tolerances.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import SuperLU, splu

from pmt_lab.errors import WorkFailedError
from pmt_lab.morph import energy as en
from pmt_lab.morph.mesh import FilmMesh, FloatArray, IntArray, boundary_edges, hinges

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: Paper values (Table 2): linear ratios after drying, rods and membrane.
PAPER_ROD_RATIO = 0.963
PAPER_MEMBRANE_RATIO = 0.644
#: Parent-film thickness (measured 0.33 ± 0.02 mm) and swelling ratio (1.70).
PAPER_THICKNESS = 0.33
PAPER_SWELLING = 1.70


@dataclass(frozen=True)
class FilmMaterials:
    """Process and material parameters (paper defaults).

    Attributes
    ----------
    rod_ratio, membrane_ratio
        ``r`` and ``s``: dried / swollen length of exposed and unexposed film.
    thickness
        Parent (dry, unswollen) film thickness, mm. Each material's rest thickness is
        ``thickness * swelling * ratio`` (isotropic swelling and shrinkage).
    swelling
        Swollen / parent length.
    rod_modulus, membrane_modulus
        Young's moduli, MPa.
    """

    rod_ratio: float = PAPER_ROD_RATIO
    membrane_ratio: float = PAPER_MEMBRANE_RATIO
    thickness: float = PAPER_THICKNESS
    swelling: float = PAPER_SWELLING
    rod_modulus: float = en.ROD_MODULUS
    membrane_modulus: float = en.MEMBRANE_MODULUS

    def __post_init__(self) -> None:
        from pmt_lab.errors import BadInputError

        for name in ("rod_ratio", "membrane_ratio"):
            v = getattr(self, name)
            if not 0.1 <= v <= 1.5:
                raise BadInputError(f"{name} must be in [0.1, 1.5], got {v}")
        if not 0.01 <= self.thickness <= 5.0:
            raise BadInputError(f"thickness must be in [0.01, 5] mm, got {self.thickness}")
        if not 1.0 <= self.swelling <= 5.0:
            raise BadInputError(f"swelling must be in [1, 5], got {self.swelling}")
        if self.rod_modulus <= 0 or self.membrane_modulus <= 0:
            raise BadInputError("moduli must be > 0 MPa")


@dataclass
class SolverOptions:
    """Solver settings.

    Attributes
    ----------
    steps
        Continuation increments from as-exposed to dried.
    step_iterations
        Newton iterations per intermediate increment.
    max_iterations
        Newton iterations allowed in the last increment.
    xtol
        Displacement tolerance (largest vertex move of a step), mm.
    gtol
        Gradient tolerance (largest force entry), N.
    max_move
        Largest vertex move of one Newton step, in mean edge lengths (trust region).
    """

    steps: int = 12
    step_iterations: int = 15
    max_iterations: int = 200
    xtol: float = 1e-5
    gtol: float = 1e-4
    max_move: float = 0.3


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
    faces = mesh.faces
    m = len(faces)
    local = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1)
    key = np.sort(local, axis=2).reshape(-1, 2)
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    owner = np.repeat(np.arange(m), 3)
    rod_count = np.bincount(inverse.reshape(-1), mesh.rod[owner].astype(np.int64))
    # an edge of a rod triangle on the rod's boundary: no second rod triangle shares it
    on_boundary = (rod_count[inverse.reshape(-1)] == 1) & mesh.rod[owner]
    on_boundary = on_boundary.reshape(m, 3)
    vec = mesh.vertices[local[:, :, 1]] - mesh.vertices[local[:, :, 0]]
    length = np.where(on_boundary, np.linalg.norm(vec, axis=2), -1.0)
    fibre = np.flatnonzero(on_boundary.any(axis=1))
    pick = np.argmax(length[fibre], axis=1)
    d = vec[fibre, pick]
    return fibre, d / np.linalg.norm(d, axis=1)[:, None]


class FilmModel:
    """A patterned film: mesh, materials, and its energy at a shrinkage level.

    Parameters
    ----------
    mesh
        Conforming flat mesh (swollen frame, mm).
    materials
        Ratios, thickness, moduli.
    """

    def __init__(self, mesh: FilmMesh, materials: FilmMaterials | None = None) -> None:
        self.mesh = mesh
        self.materials = m = materials or FilmMaterials()
        self.hinge, self.hinge_faces = hinges(mesh.faces)
        self.fibre_faces, self.fibre_direction = rod_fibres(mesh)
        self.modulus = np.where(mesh.rod, m.rod_modulus, m.membrane_modulus)
        # fibre triangles carry the rod modulus along the rod, a fraction across it
        self.modulus[self.fibre_faces] *= ROD_TRANSVERSE_FRACTION
        self.fibre_modulus = np.full(
            len(self.fibre_faces), (1.0 - ROD_TRANSVERSE_FRACTION) * m.rod_modulus
        )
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
        plate = en.plate_stiffness(self.modulus, thickness)
        self.stiffness = en.hinge_stiffness(
            self.mesh.vertices, self.mesh.faces, self.hinge, self.hinge_faces, plate
        )
        self.gauss = en.gauss_weights(self.mesh.vertices, self.mesh.faces, plate, self.boundary)
        f = self.fibre_faces
        self.fibre = en.fibre_rest(
            self.mesh.vertices,
            self.mesh.faces[f],
            self.fibre_direction,
            ratio[f],
            thickness[f],
            self.fibre_modulus,
        )

    def energy(self, x: FloatArray) -> float:
        """Total energy at positions ``x`` (n, 3), N·mm."""
        e1, _, _ = en.stretch_energy(x, self.mesh.faces, self.rest, hessian=False)
        e2, _, _ = en.bend_energy(x, self.hinge, self.stiffness, hessian=False, grad_needed=False)
        e3, _, _ = en.gauss_energy(x, self.mesh.faces, self.gauss, hessian=False)
        e4, _, _ = en.fibre_energy(x, self.mesh.faces[self.fibre_faces], self.fibre, False)
        return e1 + e2 + e3 + e4

    def gradient(self, x: FloatArray) -> tuple[float, FloatArray]:
        """Energy and gradient (3n,)."""
        e1, g1, _ = en.stretch_energy(x, self.mesh.faces, self.rest, hessian=False)
        e2, g2, _ = en.bend_energy(x, self.hinge, self.stiffness, hessian=False)
        e3, g3, _ = en.gauss_energy(x, self.mesh.faces, self.gauss, hessian=False)
        e4, g4, _ = en.fibre_energy(x, self.mesh.faces[self.fibre_faces], self.fibre, False)
        g1 += g3
        g1[self.fibre_faces] += g4
        return e1 + e2 + e3 + e4, self.assembler.gradient([g1, g2])

    def derivatives(self, x: FloatArray) -> tuple[float, FloatArray, sp.csr_matrix]:
        """Energy, gradient (3n,) and exact sparse Hessian (3n, 3n)."""
        e1, g1, h1 = en.stretch_energy(x, self.mesh.faces, self.rest)
        e2, g2, h2 = en.bend_energy(x, self.hinge, self.stiffness)
        e3, g3, h3 = en.gauss_energy(x, self.mesh.faces, self.gauss)
        e4, g4, h4 = en.fibre_energy(x, self.mesh.faces[self.fibre_faces], self.fibre)
        assert h1 is not None and h2 is not None and h3 is not None and h4 is not None
        g1 += g3
        g1[self.fibre_faces] += g4
        h1 += h3
        h1[self.fibre_faces] += h4
        return (
            e1 + e2 + e3 + e4,
            self.assembler.gradient([g1, g2]),
            self.assembler.hessian([h1, h2]),
        )

    def stretches(self, x: FloatArray) -> FloatArray:
        """Principal stretches per triangle relative to rest, (m, 2)."""
        return en.principal_stretches(x, self.mesh.faces, self.rest)


def newton(
    model: FilmModel,
    x: FloatArray,
    max_iterations: int,
    xtol: float,
    gtol: float,
    history: list[tuple[int, int, float, float]] | None = None,
    increment: int = 0,
    max_move: float = np.inf,
) -> tuple[FloatArray, int, float, float, bool]:
    """Damped Newton on the exact Hessian from ``x``.

    Returns
    -------
    x, iterations, residual, last_step, converged
        Positions (n, 3), accepted steps, largest gradient entry (N), largest vertex
        move of the last step (mm), whether both tolerances were met.
    """
    n = len(x)
    lam = 1e-4
    energy, grad, hess = model.derivatives(x)
    residual = float(np.abs(grad).max())
    last = np.inf
    its = 0
    eye = sp.identity(3 * n, format="csr")
    for _ in range(max_iterations):
        if residual < gtol and last < xtol:
            return x, its, residual, last, True
        diag = np.abs(hess.diagonal())
        floor = 1e-9 * float(diag.mean()) + 1e-300
        scale = sp.diags(np.maximum(diag, floor))
        accepted = False
        for _attempt in range(30):
            a = (hess + lam * scale + floor * 1e-3 * eye).tocsc()
            try:
                lu = splu(
                    a,
                    permc_spec="MMD_AT_PLUS_A",
                    diag_pivot_thresh=0.0,
                    options={"SymmetricMode": True},
                )
                d = -lu.solve(grad)
            except RuntimeError:
                lam *= 8.0
                continue
            if not _positive_definite(lu) or not np.all(np.isfinite(d)) or float(grad @ d) >= 0:
                # an indefinite model would step toward a saddle (e.g. the flat state)
                lam *= 8.0
                continue
            move = np.linalg.norm(d.reshape(n, 3), axis=1).max()
            if move > max_move:
                # trust region: a long step folds soft membrane through itself
                d *= max_move / move
            trial = x + d.reshape(n, 3)
            # a trial step may collapse a triangle: its energy is inf and it is rejected
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                e_new = model.energy(trial)
            if np.isfinite(e_new) and e_new <= energy:
                accepted = True
                break
            lam *= 8.0
        if not accepted:
            # nothing lowers the energy: numerically at a minimum
            last = 0.0
            break
        last = float(np.linalg.norm(d.reshape(n, 3), axis=1).max())
        x = trial
        its += 1
        lam = max(lam / 4.0, 1e-12)
        energy, grad, hess = model.derivatives(x)
        residual = float(np.abs(grad).max())
        if history is not None:
            history.append((increment, its, energy, residual))
    converged = residual < gtol and last < xtol
    return x, its, residual, last, converged


def _positive_definite(lu: SuperLU) -> bool:
    """All pivots of a symmetric-mode LU are positive (Sylvester's law of inertia)."""
    perm_r = lu.perm_r
    perm_c = lu.perm_c
    if not np.array_equal(perm_r, perm_c):
        return True  # off-diagonal pivoting: inertia unknown, rely on the energy test
    return bool(np.all(lu.U.diagonal() > 0))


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
    opts = options or SolverOptions()
    start = time.perf_counter()
    flat = model.mesh.vertices
    n = len(flat)
    x = np.column_stack([flat, np.zeros(n) if seed_z is None else np.asarray(seed_z)])
    edge = model.mesh.edge_length
    history: list[tuple[int, int, float, float]] = []
    total = 0
    residual = last = np.inf
    converged = False
    for k in range(1, opts.steps + 1):
        model.set_shrinkage(k / opts.steps)
        final = k == opts.steps
        its_max = opts.max_iterations if final else opts.step_iterations
        gtol = opts.gtol if final else 100 * opts.gtol
        xtol = opts.xtol if final else 100 * opts.xtol
        x, its, residual, last, converged = newton(
            model, x, its_max, xtol, gtol, history, k, opts.max_move * edge
        )
        total += its
        if progress:
            progress(f"shrinkage {k}/{opts.steps}: {its} Newton steps, residual {residual:.2e} N")
    if not np.all(np.isfinite(x)):
        raise WorkFailedError("morph solver diverged (non-finite positions)")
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
        seconds=time.perf_counter() - start,
        vertices=n,
        faces=len(model.mesh.faces),
        history=history,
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
