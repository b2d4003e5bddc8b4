"""
adjoint.py
----------

Sensitivities of the film's equilibrium to its flat pattern, by the adjoint method.

The equilibrium ``g(x, X) = ∂E/∂x = 0`` ties the dried positions ``x`` (n, 3) to the flat
(swollen, bitmap-frame) positions ``X`` (n, 2) of the film mesh: every rest quantity of
the energy — each triangle's rest metric and area, each hinge's stiffness
``k_e ∝ |e|² / Ā_e``, each vertex's angle-defect weight, each rod fibre's direction and
coefficient — is a closed-form function of ``X``. For an objective ``J(x)``,

    dJ/dX = −λᵀ ∂g/∂X,   H λ = ∂J/∂x,

with ``H`` the exact Hessian the Newton solver already assembles (gauged the same way:
six held coordinates, so ``H`` is positive definite at a stable equilibrium). The one
new piece is the mixed product ``λᵀ ∂g/∂X = ∂/∂X (λᵀ g)``, computed per element:
``λᵀ g_e`` is written in closed form in the element's flat coordinates, with the
x-derivatives (metric change along ``λ``, hinge and corner angle gradients from the
compiled kernels) held fixed, and differentiated in each flat coordinate by the complex
step (exact to rounding: no subtraction, no truncation error) or, for the angle-defect
weights that couple a vertex's cell, by the chain rule through the face areas.

The film mesh is not remeshed while ``X`` changes: :class:`FlatMap` moves it with the
crease pattern by fixed barycentric coordinates (:func:`set_flat` updates a model's rest
data in place, the rod fibres keeping the edge that gives their direction).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from pmt_lab.morph import energy as en
from pmt_lab.morph import kernels as kn
from pmt_lab.morph.linear import SymmetricSystem
from pmt_lab.morph.mesh import FloatArray, IntArray
from pmt_lab.morph.solver import FilmModel, _hinge_arm, gauge_dofs, membrane_edge, newton

logger = logging.getLogger(__name__)

#: Complex-step size (relative to 1 mm coordinates): far below rounding in the real part.
COMPLEX_STEP = 1e-30


# --- film mesh following the crease pattern --------------------------------------------


@dataclass(frozen=True)
class FlatMap:
    """Film-mesh flat positions as a fixed linear function of the crease pattern.

    ``X = X0 + B (P − P0) L`` with ``P`` the crease-pattern vertices (k, 2) in the
    design frame, ``L`` (2, 2) the design-to-bitmap frame's linear part and ``B``
    (n, k) the barycentric coordinates of each film vertex in its crease-pattern
    triangle (vertices outside the pattern — a full perimeter's outer half-ring — take
    the nearest triangle's extrapolation). ``B`` is fixed once, so the film mesh moves
    with the pattern without remeshing.

    Attributes
    ----------
    flat0 : (n, 2) float
        Film-mesh flat positions at ``pattern0``, mm (bitmap frame).
    pattern0 : (k, 2) float
        Crease-pattern vertices, mm (design frame).
    linear : (2, 2) float
        Design frame -> bitmap frame, row vectors (``p @ linear``).
    weights : (n, k) sparse
        Barycentric matrix ``B``.
    """

    flat0: FloatArray
    pattern0: FloatArray
    linear: FloatArray
    weights: sp.csr_matrix

    def flat(self, pattern: FloatArray) -> FloatArray:
        """Film flat positions (n, 2), mm, for crease-pattern vertices (k, 2)."""
        return np.asarray(self.flat0 + self.weights @ ((pattern - self.pattern0) @ self.linear))

    def pull_back(self, d_flat: FloatArray) -> FloatArray:
        """``∂J/∂P`` (k, 2) from ``∂J/∂X`` (n, 2)."""
        return np.asarray((self.weights.T @ d_flat) @ self.linear.T)


def barycentric_map(points: FloatArray, corners: FloatArray, triangles: IntArray) -> sp.csr_matrix:
    """Barycentric coordinates of ``points`` (n, 2) in a triangulation, as a sparse
    (n, k) matrix: each point in the triangle where its smallest coordinate is largest
    among the 12 nearest by centroid (inside: all ≥ 0; outside: the nearest
    extrapolation)."""
    from scipy.spatial import cKDTree

    tri = corners[triangles]
    k = min(12, len(triangles))
    _, cand = cKDTree(tri.mean(axis=1)).query(points, k=k)
    cand = np.atleast_2d(cand).reshape(len(points), -1)
    a, b, c = tri[cand, 0], tri[cand, 1], tri[cand, 2]
    v0, v1 = b - a, c - a
    v2 = points[:, None, :] - a
    den = v0[..., 0] * v1[..., 1] - v0[..., 1] * v1[..., 0]
    l1 = (v2[..., 0] * v1[..., 1] - v2[..., 1] * v1[..., 0]) / den
    l2 = (v0[..., 0] * v2[..., 1] - v0[..., 1] * v2[..., 0]) / den
    l0 = 1.0 - l1 - l2
    pick = np.argmax(np.minimum(np.minimum(l0, l1), l2), axis=1)
    rows = np.arange(len(points))
    face = triangles[cand[rows, pick]]
    w = np.column_stack([l0[rows, pick], l1[rows, pick], l2[rows, pick]])
    return sp.csr_matrix(
        (w.reshape(-1), (np.repeat(rows, 3), face.reshape(-1))),
        shape=(len(points), len(corners)),
    )


def fibre_edges(model: FilmModel) -> IntArray:
    """Which edge (corner ``k`` -> ``k + 1``) of each fibre triangle gives its
    direction, shape (f,): the one parallel to the model's fibre direction."""
    tri = model.mesh.vertices[model.fibre_triangles]
    vec = np.roll(tri, -1, axis=1) - tri
    unit = vec / np.maximum(np.linalg.norm(vec, axis=2, keepdims=True), 1e-300)
    cos = np.abs(np.einsum("fkj,fj->fk", unit, model.fibre_direction))
    return np.asarray(np.argmax(cos, axis=1), dtype=np.int64)


def set_flat(model: FilmModel, flat: FloatArray, edges: IntArray) -> None:
    """Give ``model`` new flat positions (n, 2), mm, on the same mesh topology.

    Rest metrics, hinge stiffnesses, angle-defect weights and fibre rest data are
    recomputed at the model's shrinkage; each fibre keeps the edge ``edges`` (from
    :func:`fibre_edges`) that gives its direction.
    """
    model.mesh.vertices = np.ascontiguousarray(flat, dtype=np.float64)
    tri = model.mesh.vertices[model.fibre_triangles]
    rows = np.arange(len(edges))
    d = tri[rows, (edges + 1) % 3] - tri[rows, edges]
    model.fibre_direction = d / np.linalg.norm(d, axis=1)[:, None]
    bias = getattr(model, "bias_hinges", np.zeros(0, np.int64))
    if len(bias):
        model._bias_arm = _hinge_arm(
            model.mesh.vertices, model.mesh.faces, model.hinge, model.hinge_faces
        )[bias]
    level = model._t
    model._t = -1.0
    model.set_shrinkage(level)


# --- mixed derivatives ------------------------------------------------------------------


def _ratio(model: FilmModel) -> FloatArray:
    """Each triangle's linear rest ratio at the model's shrinkage, (m,)."""
    t = model._t
    return np.asarray(1.0 - t * (1.0 - model.final_ratio))


def _thickness(model: FilmModel) -> FloatArray:
    m = model.materials
    return np.asarray(m.thickness * m.swelling * _ratio(model))


def plate(model: FilmModel) -> FloatArray:
    """Plate stiffness per triangle at the model's shrinkage, N·mm, (m,) (the bending
    modulus where the material model has one apart from the stretching modulus)."""
    modulus = getattr(model, "bending_modulus", model.modulus)
    return en.plate_stiffness(modulus, _thickness(model))


def _signed_area(p: NDArray[np.complex128] | FloatArray) -> NDArray[np.complex128]:
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    return np.asarray(0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]))


def _area_gradient(p: FloatArray) -> FloatArray:
    """∂(signed area)/∂(P0, P1, P2) of triangles (m, 3, 2) -> (m, 3, 2)."""
    nxt, prv = np.roll(p, -1, axis=1), np.roll(p, -2, axis=1)
    return np.asarray(0.5 * np.stack([nxt[..., 1] - prv[..., 1], prv[..., 0] - nxt[..., 0]], -1))


def _complex_gradient(func: object, p: FloatArray, *args: object) -> FloatArray:
    """Gradient of ``func(p, *args)`` (e,) in each coordinate of ``p`` (e, c, 2), by the
    complex step, shape (e, c, 2)."""
    out = np.empty(p.shape)
    for corner in range(p.shape[1]):
        for axis in range(2):
            q = p.astype(np.complex128)
            q[:, corner, axis] += 1j * COMPLEX_STEP
            out[:, corner, axis] = np.imag(func(q, *args)) / COMPLEX_STEP  # type: ignore[operator]
    return out


def _stretch_pairing(
    p: NDArray[np.complex128],
    ratio2: FloatArray,
    k: FloatArray,
    v: FloatArray,
    s1: FloatArray,
) -> NDArray[np.complex128]:
    """``λᵀ g`` of the stretching term per triangle in its flat corners ``p`` (m, 3, 2).

    With the rest metric ``ḡ = (a, b, c)``, ``Δ = ac − b²`` and the energy
    ``W = k √Δ (tr(ḡ⁻¹ g) + Δ / det g − 3)``: ``λᵀ g = k (N Δ^{-1/2} − s1 Δ^{3/2})``,
    ``N = c v0 − 2 b v1 + a v2``, ``v`` the metric change along ``λ``, ``s1 =
    (g22 v0 − 2 g12 v1 + g11 v2) / det g²``.
    """
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    a = ratio2 * np.einsum("ij,ij->i", d1, d1)
    b = ratio2 * np.einsum("ij,ij->i", d1, d2)
    c = ratio2 * np.einsum("ij,ij->i", d2, d2)
    delta = a * c - b * b
    n = c * v[:, 0] - 2.0 * b * v[:, 1] + a * v[:, 2]
    return np.asarray(k * (n / np.sqrt(delta) - s1 * delta**1.5))


def _fibre_pairing(
    p: NDArray[np.complex128],
    edge: IntArray,
    xs: FloatArray,
    lam: FloatArray,
    ratio2: FloatArray,
    coefficient: FloatArray,
) -> NDArray[np.complex128]:
    """``λᵀ g`` of the fibre term per fibre triangle in its flat corners ``p`` (f, 3, 2):
    ``C ε (F d)·(F λ-image) / r²`` with the fibre weights ``w = D̄⁻¹ d`` and ``C``
    (∝ the flat area) recomputed from ``p``; ``coefficient`` is ``C`` over the flat
    area."""
    rows = np.arange(len(edge))
    d = p[rows, (edge + 1) % 3] - p[rows, edge]
    d = d / np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    # D̄ = [e1 e2] (columns); c = D̄⁻¹ d
    c0 = (e2[:, 1] * d[:, 0] - e2[:, 0] * d[:, 1]) / det
    c1 = (-e1[:, 1] * d[:, 0] + e1[:, 0] * d[:, 1]) / det
    w = np.stack([-c0 - c1, c0, c1], axis=1)
    u = np.einsum("fk,fkj->fj", w, xs)
    v = np.einsum("fk,fkj->fj", w, lam)
    eps = 0.5 * (np.einsum("fj,fj->f", u, u) / ratio2 - 1.0)
    area = 0.5 * det * np.sign(det.real)
    return np.asarray(coefficient * area * eps * np.einsum("fj,fj->f", u, v) / ratio2)


def _scatter(n: int, elements: IntArray, blocks: FloatArray) -> FloatArray:
    """Sum per-element per-corner 2-vectors (e, c, 2) onto vertices -> (n, 2)."""
    out = np.zeros((n, 2))
    np.add.at(out, elements.reshape(-1), blocks.reshape(-1, 2))
    return out


def mixed_product(model: FilmModel, x: FloatArray, lam: FloatArray, edges: IntArray) -> FloatArray:
    """``λᵀ ∂g/∂X = ∂(λᵀ g)/∂X`` at fixed ``x``, shape (n, 2), N.

    Parameters
    ----------
    model
        The film at its shrinkage (its flat positions ``X`` are ``model.mesh.vertices``).
    x : (n, 3) float
        Positions, mm.
    lam : (n, 3) float
        The direction ``λ`` (the adjoint), mm/N·(objective units).
    edges : (f,) int
        Fibre direction edges (:func:`fibre_edges`).
    """
    mesh = model.mesh
    flat, faces = mesh.vertices, mesh.faces
    n = len(flat)
    p = flat[faces]
    out = np.zeros((n, 2))
    # stretching: metric change along λ, v = dq·λ
    xe1, xe2 = x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]]
    le1, le2 = lam[faces[:, 1]] - lam[faces[:, 0]], lam[faces[:, 2]] - lam[faces[:, 0]]
    v = np.column_stack(
        [
            2.0 * np.einsum("ij,ij->i", xe1, le1),
            np.einsum("ij,ij->i", xe1, le2) + np.einsum("ij,ij->i", xe2, le1),
            2.0 * np.einsum("ij,ij->i", xe2, le2),
        ]
    )
    g11 = np.einsum("ij,ij->i", xe1, xe1)
    g12 = np.einsum("ij,ij->i", xe1, xe2)
    g22 = np.einsum("ij,ij->i", xe2, xe2)
    det_g = g11 * g22 - g12**2
    s1 = (g22 * v[:, 0] - 2.0 * g12 * v[:, 1] + g11 * v[:, 2]) / det_g**2
    rest = model.rest
    k = rest.coefficient / np.sqrt(rest.det_metric)
    ratio = _ratio(model)
    grad = _complex_gradient(_stretch_pairing, p, ratio**2, k, v, s1)
    out += _scatter(n, faces, grad)
    # hinges: λᵀ g = 2 k θ (∇θ·λ), k = C |e|² / Ā_e
    hinge, hf = model.hinge, model.hinge_faces
    theta, dtheta, _ = kn.hinge_angles(x, hinge, kn.GRADIENT)
    dot = np.einsum("ek,ek->e", dtheta, lam[hinge].reshape(len(hinge), 12))
    dk = 2.0 * theta * dot  # ∂(λᵀg)/∂k
    e = flat[hinge[:, 1]] - flat[hinge[:, 0]]
    length2 = np.einsum("ij,ij->i", e, e)
    area = np.abs(_signed_area(p).real)
    area_e = area[hf[:, 0]] + area[hf[:, 1]]
    # rest-curvature hinges (rods): λᵀ g adds −2 k θ0 (∇θ·λ), θ0 = c · 2 Ā_e / (3 |e|)
    bias = getattr(model, "bias_hinges", np.zeros(0, np.int64))
    d_len2 = np.zeros(len(hinge))
    d_area_e = np.zeros(len(hinge))
    if len(bias):
        theta0 = model.rest_angle
        dk[bias] += -2.0 * theta0 * dot[bias]
        d_theta0 = -2.0 * model.stiffness[bias] * dot[bias]
        # θ0 ∝ Ā_e / |e| = Ā_e (|e|²)^(-1/2)
        d_area_e[bias] += d_theta0 * theta0 / area_e[bias]
        d_len2[bias] += -0.5 * d_theta0 * theta0 / length2[bias]
    coeff = model.stiffness * area_e / length2
    d_len2 += dk * coeff / area_e
    d_area_e += -dk * coeff * length2 / area_e**2
    np.add.at(out, hinge[:, 1], 2.0 * d_len2[:, None] * e)
    np.add.at(out, hinge[:, 0], -2.0 * d_len2[:, None] * e)
    d_area = np.bincount(hf.reshape(-1), np.repeat(d_area_e, 2), minlength=len(faces))
    # angle defects: λᵀ g = −Σ_c w_c (∇θ_c·λ), w_c = c_K D_v, D_v = cell_v / compliance_v
    lam_blocks = lam[faces].reshape(len(faces), 9)
    tau = np.empty((len(faces), 3))
    for corner in range(3):
        unit = np.zeros((len(faces), 3))
        unit[:, corner] = 1.0
        _, g_corner, _ = kn.gauss(x, faces, unit, kn.GRADIENT)
        tau[:, corner] = -np.einsum("ik,ik->i", g_corner, lam_blocks)  # ∇θ_c·λ
    d_plate = plate(model)
    cell = np.bincount(faces.reshape(-1), np.repeat(area, 3), minlength=n)
    compliance = np.bincount(faces.reshape(-1), np.repeat(area / d_plate, 3), minlength=n)
    d_v = cell / np.maximum(compliance, 1e-300)
    interior = np.ones(n, dtype=bool)
    interior[model.boundary] = False
    sigma = -en.GAUSS_CALIBRATION * np.bincount(faces.reshape(-1), tau.reshape(-1), minlength=n)
    sigma[~interior] = 0.0
    # ∂D_v/∂A_f = (1 − D_v / D_f) / compliance_v
    per_corner = sigma[faces] * (1.0 - d_v[faces] / d_plate[:, None]) / compliance[faces]
    d_area += per_corner.sum(axis=1)
    sign = np.sign(_signed_area(p).real)
    out += _scatter(n, faces, (d_area * sign)[:, None, None] * _area_gradient(p))
    # rod fibres
    if len(model.fibre_faces):
        tri = model.fibre_triangles
        fib = model.fibre
        fibre_area = 0.5 * np.abs(
            np.linalg.det(
                np.stack(
                    [
                        p[model.fibre_faces, 1] - p[model.fibre_faces, 0],
                        p[model.fibre_faces, 2] - p[model.fibre_faces, 0],
                    ],
                    axis=2,
                )
            )
        )
        per_area = fib.coefficient / fibre_area
        grad_f = _complex_gradient(
            _fibre_pairing, flat[tri], edges, x[tri], lam[tri], fib.ratio2, per_area
        )
        out += _scatter(n, tri, grad_f)
    return out


def pairing(model: FilmModel, x: FloatArray, lam: FloatArray) -> float:
    """``λᵀ g(x, X)`` (N·mm per mm of ``λ``): what :func:`mixed_product` differentiates."""
    _, grad = model.gradient(x)
    return float(grad @ lam.reshape(-1))


# --- equilibrium and adjoint solves -----------------------------------------------------


@dataclass
class Equilibrium:
    """A converged equilibrium with its factorised gauged Hessian.

    Attributes
    ----------
    x : (n, 3) float
        Positions, mm.
    energy
        N·mm.
    iterations
        Newton steps taken to reach it (from the warm start).
    residual
        Largest force entry, N.
    converged
        Tolerances met.
    held : (6,) int
        Gauge coordinates of the factorisation.
    """

    x: FloatArray
    energy: float
    iterations: int
    residual: float
    converged: bool
    held: IntArray
    factor: object
    hessian: FloatArray


class EquilibriumSolver:
    """Warm-started equilibria of one film topology and their adjoint solves.

    Parameters
    ----------
    model
        The film at full shrinkage.
    max_iterations, xtol, gtol
        Newton settings of a warm re-solve (mm, N).
    linear_solver
        ``auto``, ``cholmod`` or ``superlu``.
    max_move
        Largest vertex move of one Newton step, in mean membrane edges.
    """

    def __init__(
        self,
        model: FilmModel,
        max_iterations: int = 60,
        xtol: float = 1e-6,
        gtol: float = 1e-6,
        linear_solver: str = "auto",
        max_move: float = 0.3,
    ) -> None:
        self.max_move = max_move
        self.model = model
        asm = model.assembler
        self.system = SymmetricSystem(asm.indptr, asm.cols, backend=linear_solver)
        self.max_iterations = max_iterations
        self.xtol = xtol
        self.gtol = gtol

    def solve(self, x0: FloatArray) -> Equilibrium:
        """Newton from ``x0`` at the model's current flat positions, then factorise."""
        model = self.model
        with threadpool_limits(limits=1, user_api="blas"):
            x, its, residual, _, converged = newton(
                model,
                x0,
                self.max_iterations,
                self.xtol,
                self.gtol,
                max_move=self.max_move * membrane_edge(model.mesh),
                system=self.system,
            )
            held = gauge_dofs(x)
            self.system.hold(held)
            energy, grads, blocks = model.element_derivatives(x)
            data = model.assembler.hessian_data(blocks)
            gauged = self.system.gauged(data)
            factor = self.system.factor(gauged)
        converged = bool(converged and getattr(factor, "positive_definite", False))
        return Equilibrium(x, energy, its, residual, converged, held, factor, data)

    def adjoint(self, eq: Equilibrium, rhs: FloatArray) -> FloatArray:
        """``λ`` (n, 3) with ``H λ = rhs`` on the free coordinates, 0 on the held ones.

        ``rhs`` (n, 3) is ``∂J/∂x``; for an objective invariant under rigid motions it is
        balanced, so the held coordinates carry no information.
        """
        b = np.asarray(rhs, dtype=np.float64).reshape(-1).copy()
        b[eq.held] = 0.0
        with threadpool_limits(limits=1, user_api="blas"):
            lam = eq.factor.solve(b)  # type: ignore[attr-defined]
        lam[eq.held] = 0.0
        return np.asarray(lam).reshape(-1, 3)

    def stability_margin(self, eq: Equilibrium) -> float:
        """Smallest eigenvalue of the Hessian with the six gauge coordinates removed,
        N/mm (> 0: a stable equilibrium, not on the edge of a snap-through)."""
        from scipy.sparse.linalg import eigsh

        asm = self.model.assembler
        h = sp.csr_matrix((eq.hessian, asm.cols, asm.indptr), shape=(asm.n, asm.n))
        keep = np.setdiff1d(np.arange(asm.n), eq.held)
        reduced = h[keep][:, keep].tocsc()
        with threadpool_limits(limits=1, user_api="blas"):
            try:
                vals = eigsh(reduced, k=1, sigma=0.0, which="LM", return_eigenvectors=False)
            except Exception as exc:  # noqa: BLE001 - a singular matrix has margin 0
                logger.warning("stability margin not computed: %s", exc)
                return 0.0
        return float(np.min(vals))
