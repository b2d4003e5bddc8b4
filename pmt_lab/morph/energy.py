"""
energy.py
---------

Elastic energy of a shrinking rod/membrane film: stretching and bending, with analytic
gradients and exact Hessians (units: mm, MPa = N/mm², energies N·mm).

**Stretching.** Each triangle's rest shape is its flat (swollen) shape scaled by its
material's ratio (``r`` for rods, ``s`` for membrane): rest metric ``ḡ = ratio² D̄ᵀD̄``
with ``D̄`` the flat edge matrix. Both materials are incompressible neo-Hookean sheets
in plane stress,

    W = Ā h (μ / 2) (tr(ḡ⁻¹g) + det ḡ / det g − 3),   μ = Y / 3,

with ``g = DᵀD`` the current metric. The energy is a function of the three metric
entries ``q = (g11, g12, g22)``, which are quadratic in the positions, so the exact
Hessian is ``Jᵀ(∂²W/∂q²)J + Σ (∂W/∂q_a) ∂²q_a/∂x²`` with constant ``∂²q/∂x²``.

**Bending.** Discrete-shell hinges on interior edges (Grinspun et al. 2003):
``E = Σ k_e θ_e²`` with ``k_e = c_b D_e 3|e|² / Ā_e``, ``D_e`` the plate stiffness
``Y h³ / (12 (1 − ν²))`` (harmonic mean of the two faces: the hinge's compliance is the
two half-faces in series), ``Ā_e`` the two faces' area, rest angle 0 (the film is flat
when exposed). ``θ = atan2(−|u| det[u, a, b], (u × a)·(b × u))`` with ``u, a, b`` the
hinge edge and the two wing vertices from the edge's first vertex, polynomial in the
positions apart from ``|u|``; gradient and Hessian follow from the atan2 rule.
:data:`BENDING_CALIBRATION` ``c_b`` is calibrated on the cylinder: on the mesher's
near-equilateral meshes ``Σ 3|e|²/Ā_e θ²`` measures 3.1–3.3 κ² per unit area for a
cylinder and 4.0 κ² for a sphere (isotropic, mesh-size independent), i.e. it behaves
like ``3.2 (κ1² + κ2²) − 2.4 κ1κ2`` instead of the plate's ``κ1² + κ2² + 2ν κ1κ2``.
The hinges alone thus match cylindrical bending within 5 % but are 58 % soft on a
sphere (ν = 0.5) and 2.5× stiff on a saddle.

**Gaussian curvature.** The missing ``κ1κ2`` part is ``K``, and ``∫K dA`` over a
vertex's cell is its angle defect ``2π − Σ θ`` (Gauss–Bonnet). The energy adds
``Σ_v c_K D_v (2π − Σ θ)`` over interior vertices with :data:`GAUSS_CALIBRATION`
``c_K = ν + 0.375`` (``0.375 = c_b · 2.4``, the hinges' own ``K`` coefficient), so
hinges plus defects behave like ``D/2 [(κ1 + κ2)² − 2(1 − ν) κ1κ2]``: measured within
3–6 % of theory on spheres and within 5 % on cylinders, where developable bending has
no defect. The defects are intrinsic (functions of edge lengths only), so the term adds
no stiffness to a flat film beyond the hinges': the flat film's bending Hessian stays
positive semi-definite with only the rigid modes at zero (tested, with rods).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from pmt_lab.morph import kernels as kn

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Measured Young's moduli (paper Table 3), MPa.
ROD_MODULUS = 770.0
MEMBRANE_MODULUS = 0.38
#: Poisson ratio of the incompressible sheets.
POISSON = 0.5
#: Hinge calibration: cylinder plate energy D κ² / 2 over the measured hinge sum 3.2 κ².
BENDING_CALIBRATION = 0.5 / 3.2


def plate_stiffness(modulus: FloatArray | float, thickness: FloatArray | float) -> FloatArray:
    """Plate bending stiffness ``Y h³ / (12 (1 − ν²))``, N·mm."""
    return np.asarray(np.asarray(modulus) * np.asarray(thickness) ** 3 / (12 * (1 - POISSON**2)))


# --- stretching -------------------------------------------------------------------------

#: d(q)/d(e1, e2) second derivatives (6 x 6 each, constant): q = (e1.e1, e1.e2, e2.e2)
_I3 = np.eye(3)
_Z3 = np.zeros((3, 3))
_K_Q = np.stack(
    [
        np.block([[2 * _I3, _Z3], [_Z3, _Z3]]),
        np.block([[_Z3, _I3], [_I3, _Z3]]),
        np.block([[_Z3, _Z3], [_Z3, 2 * _I3]]),
    ]
)
#: (e1, e2) = B x for x = (x0, x1, x2)
_B = np.block([[-_I3, _I3, _Z3], [-_I3, _Z3, _I3]])
#: second derivative of det g in q
_D2DET = np.array([[0.0, 0.0, 1.0], [0.0, -2.0, 0.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class StretchRest:
    """Rest data of the triangles at one shrinkage.

    Attributes
    ----------
    inv_metric : (m, 3) float
        ``(a11, 2 a12, a22)`` of ``ḡ⁻¹``: ``tr(ḡ⁻¹ g) = inv_metric · q``.
    det_metric : (m,) float
        ``det ḡ``, mm⁴.
    coefficient : (m,) float
        ``Ā h μ / 2``, N·mm.
    """

    inv_metric: FloatArray
    det_metric: FloatArray
    coefficient: FloatArray


def stretch_rest(
    flat: FloatArray,
    faces: IntArray,
    ratio: FloatArray,
    thickness: FloatArray,
    modulus: FloatArray,
) -> StretchRest:
    """Rest metric and coefficients for triangles scaled by ``ratio``.

    Parameters
    ----------
    flat : (n, 2) float
        Flat (swollen) positions, mm.
    faces : (m, 3) int
    ratio, thickness, modulus : (m,) float
        Linear shrink ratio, rest thickness (mm) and Young's modulus (MPa) per triangle.
    """
    p = flat[faces]
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    g11 = np.einsum("ij,ij->i", d1, d1) * ratio**2
    g12 = np.einsum("ij,ij->i", d1, d2) * ratio**2
    g22 = np.einsum("ij,ij->i", d2, d2) * ratio**2
    det = g11 * g22 - g12**2
    inv = np.column_stack([g22 / det, -2.0 * g12 / det, g11 / det])
    area = 0.5 * np.sqrt(det)
    mu = modulus / 3.0
    return StretchRest(inv, det, area * thickness * mu / 2.0)


def _metric(x: FloatArray, faces: IntArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    p = x[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    q = np.column_stack(
        [
            np.einsum("ij,ij->i", e1, e1),
            np.einsum("ij,ij->i", e1, e2),
            np.einsum("ij,ij->i", e2, e2),
        ]
    )
    return q, e1, e2


def stretch_energy(
    x: FloatArray, faces: IntArray, rest: StretchRest, hessian: bool = True
) -> tuple[float, FloatArray, FloatArray | None]:
    """Neo-Hookean stretching energy.

    Parameters
    ----------
    x : (n, 3) float
        Positions, mm.
    faces : (m, 3) int
    rest
        From :func:`stretch_rest`.
    hessian
        Also return the per-triangle Hessians.

    Returns
    -------
    energy
        N·mm.
    grad : (m, 9) float
        Per-triangle gradient blocks ``(x0, x1, x2)``, N.
    hess : (m, 9, 9) float or None
        Per-triangle exact Hessians, N/mm.
    """
    q, e1, e2 = _metric(x, faces)
    c = rest.coefficient
    det = q[:, 0] * q[:, 2] - q[:, 1] ** 2
    d = det / rest.det_metric  # det(ḡ⁻¹g)
    trace = np.einsum("ij,ij->i", rest.inv_metric, q)
    energy = float(np.sum(c * (trace + 1.0 / d - 3.0)))
    # dW/dq
    grad_det = np.column_stack([q[:, 2], -2.0 * q[:, 1], q[:, 0]]) / rest.det_metric[:, None]
    f_d = -c / d**2
    w_q = c[:, None] * rest.inv_metric + f_d[:, None] * grad_det
    # dq/de (m, 3, 6)
    zero = np.zeros_like(e1)
    jq = np.stack(
        [
            np.concatenate([2 * e1, zero], axis=1),
            np.concatenate([e2, e1], axis=1),
            np.concatenate([zero, 2 * e2], axis=1),
        ],
        axis=1,
    )
    grad_e = (w_q[:, None, :] @ jq)[:, 0, :]
    grad = grad_e @ _B
    if not hessian:
        return energy, grad, None
    f_dd = 2.0 * c / d**3
    w_qq = f_dd[:, None, None] * _outer(grad_det, grad_det)
    w_qq += (f_d / rest.det_metric)[:, None, None] * _D2DET
    h_e = np.transpose(jq, (0, 2, 1)) @ w_qq @ jq
    h_e += (w_q @ _K_Q.reshape(3, 36)).reshape(-1, 6, 6)
    hess = _B.T @ h_e @ _B
    return energy, grad, hess


def principal_stretches(x: FloatArray, faces: IntArray, rest: StretchRest) -> FloatArray:
    """Principal stretches of each triangle relative to its rest shape, shape (m, 2)."""
    q, _, _ = _metric(x, faces)
    det = q[:, 0] * q[:, 2] - q[:, 1] ** 2
    trace = np.einsum("ij,ij->i", rest.inv_metric, q)
    d = det / rest.det_metric
    disc = np.sqrt(np.maximum(0.25 * trace**2 - d, 0.0))
    lam2 = np.column_stack([0.5 * trace - disc, 0.5 * trace + disc])
    return np.asarray(np.sqrt(np.maximum(lam2, 0.0)))


# --- bending ----------------------------------------------------------------------------


def _outer(p: FloatArray, q: FloatArray) -> FloatArray:
    """Batched outer products (e, i) x (e, j) -> (e, i, j)."""
    return np.asarray(p[:, :, None] * q[:, None, :])


def _mode(hessian: bool, grad_needed: bool = True) -> int:
    if hessian:
        return kn.HESSIAN
    return kn.GRADIENT if grad_needed else kn.ENERGY


def dihedral(x: FloatArray, hinge: IntArray) -> FloatArray:
    """Signed bend angle of each hinge, radians (0 flat), shape (e,)."""
    return kn.hinge_angles(x, hinge, kn.ENERGY)[0]


def dihedral_derivatives(
    x: FloatArray, hinge: IntArray, hessian: bool = True
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Bend angle with its gradient and Hessian (compiled: :mod:`.kernels`).

    Returns
    -------
    theta : (e,) float
        Radians.
    grad : (e, 12) float
        dθ/d(x_i, x_j, x_k, x_l), 1/mm.
    hess : (e, 12, 12) float or None
        Exact second derivatives, 1/mm².
    """
    theta, grad, hess = kn.hinge_angles(x, hinge, _mode(hessian))
    return theta, grad, hess if hessian else None


def hinge_stiffness(
    flat: FloatArray,
    faces: IntArray,
    hinge: IntArray,
    hinge_faces: IntArray,
    plate: FloatArray,
) -> FloatArray:
    """Hinge stiffness ``k_e = c_b D_e 3|e|² / Ā_e`` from the flat mesh, N·mm.

    ``|e|² / Ā_e`` is taken in the flat state: it does not change under a uniform
    shrink, and a rod/membrane edge has no single rest scale.
    """
    p = flat[faces]
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    e = flat[hinge[:, 1]] - flat[hinge[:, 0]]
    length2 = np.einsum("ij,ij->i", e, e)
    area_e = area[hinge_faces[:, 0]] + area[hinge_faces[:, 1]]
    da, db = plate[hinge_faces[:, 0]], plate[hinge_faces[:, 1]]
    d_e = 2.0 * da * db / (da + db)
    return np.asarray(BENDING_CALIBRATION * d_e * 3.0 * length2 / area_e)


def bend_energy(
    x: FloatArray,
    hinge: IntArray,
    stiffness: FloatArray,
    hessian: bool = True,
    grad_needed: bool = True,
) -> tuple[float, FloatArray, FloatArray | None]:
    """Hinge bending energy ``Σ k θ²`` with per-hinge gradient (e, 12) and Hessian
    (e, 12, 12) (the gradient is empty when neither it nor the Hessian is asked for)."""
    energy, grad, hess = kn.bend(x, hinge, stiffness, _mode(hessian, grad_needed))
    return energy, grad, hess if hessian else None


# --- assembly ---------------------------------------------------------------------------


class Assembler:
    """Scatter per-element blocks into a global gradient and a sparse Hessian.

    The COO -> CSR pattern is computed once; each assembly is one ``bincount``.

    Parameters
    ----------
    n_vertices
        Vertex count (3 DOF each).
    elements
        Element vertex lists, e.g. faces (m, 3) and hinges (e, 4).
    """

    def __init__(self, n_vertices: int, elements: list[IntArray]) -> None:
        self.n = 3 * n_vertices
        rows, cols = [], []
        self.dofs = []
        for el in elements:
            dof = (3 * el[:, :, None] + np.arange(3)).reshape(len(el), -1)
            self.dofs.append(dof)
            k = dof.shape[1]
            rows.append(np.repeat(dof, k, axis=1).reshape(-1))
            cols.append(np.tile(dof, (1, k)).reshape(-1))
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        key = r * self.n + c
        uniq, self.inverse = np.unique(key, return_inverse=True)
        self.rows = uniq // self.n
        self.cols = uniq % self.n
        self.nnz = len(uniq)
        # CSR structure (keys are sorted row-major)
        self.indptr = np.searchsorted(self.rows, np.arange(self.n + 1)).astype(np.int64)

    def gradient(self, blocks: list[FloatArray]) -> FloatArray:
        """Global gradient (3n,) from per-element blocks."""
        out = np.zeros(self.n)
        for dof, g in zip(self.dofs, blocks, strict=True):
            np.add.at(out, dof.reshape(-1), g.reshape(-1))
        return out

    def hessian_data(self, blocks: list[FloatArray]) -> FloatArray:
        """Data (nnz,) of the global Hessian in the CSR order of ``indptr``/``cols``."""
        weights = np.concatenate([b.reshape(-1) for b in blocks])
        return np.bincount(self.inverse, weights=weights, minlength=self.nnz).astype(
            np.float64, copy=False
        )

    def hessian(self, blocks: list[FloatArray]) -> sp.csr_matrix:
        """Global sparse Hessian (3n, 3n) from per-element blocks."""
        data = self.hessian_data(blocks)
        return sp.csr_matrix((data, self.cols, self.indptr), shape=(self.n, self.n))


# --- Gaussian curvature -----------------------------------------------------------------

#: Coefficient of the angle-defect term, in units of the plate stiffness ``D``. The
#: calibrated hinge sum carries ``c_b (3.2 (κ1² + κ2²) − 2.4 κ1κ2) = ½(κ1² + κ2²)
#: − 0.375 κ1κ2`` per unit area; the plate asks for ``½(κ1² + κ2²) + ν κ1κ2``, so the
#: Gaussian term adds ``(ν + 0.375) D K``, integrated over the film as ``D`` times the
#: angle defects (Gauss–Bonnet: ``∫K dA`` over a vertex's cell is its defect).
GAUSS_CALIBRATION = POISSON + BENDING_CALIBRATION * 2.4


def gauss_weights(
    flat: FloatArray, faces: IntArray, plate: FloatArray, boundary: IntArray
) -> FloatArray:
    """Per-corner weight ``c_K D_v`` of the angle-defect term, N·mm, shape (m, 3).

    ``D_v`` is the area-weighted harmonic mean of the plate stiffness of the triangles
    around vertex ``v`` (the cell's faces bend in series, as at a hinge); corners at
    boundary vertices weigh 0 (a free edge has no angle defect).

    Parameters
    ----------
    flat : (n, 2) float
        Flat positions, mm.
    faces : (m, 3) int
    plate : (m,) float
        Plate stiffness per triangle, N·mm.
    boundary : (b,) int
        Boundary vertex indices.
    """
    n = len(flat)
    p = flat[faces]
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    cell = np.bincount(faces.reshape(-1), np.repeat(area, 3), minlength=n)
    compliance = np.bincount(faces.reshape(-1), np.repeat(area / plate, 3), minlength=n)
    d_v = cell / np.maximum(compliance, 1e-300)
    d_v[boundary] = 0.0
    return np.asarray(GAUSS_CALIBRATION * d_v[faces])


def gauss_energy(
    x: FloatArray,
    faces: IntArray,
    weights: FloatArray,
    hessian: bool = True,
    grad_needed: bool = True,
) -> tuple[float, FloatArray, FloatArray | None]:
    """Gaussian-curvature energy ``Σ_v c_K D_v (2π − Σ θ)`` over interior vertices.

    Written per triangle, ``−Σ_corners w θ`` plus the constant ``2π Σ_v w_v``, so it
    assembles with the stretching blocks (same faces).

    Parameters
    ----------
    x : (n, 3) float
        Positions, mm.
    faces : (m, 3) int
    weights : (m, 3) float
        From :func:`gauss_weights`, N·mm.
    hessian, grad_needed
        Whether to compute the Hessian blocks, and the gradient blocks (without them
        only the angles are computed: the line search's energy evaluations).

    Returns
    -------
    energy
        N·mm (0 for any flat state).
    grad : (m, 9) float
        Per-triangle gradient blocks, N (empty (0, 9) when not ``grad_needed``).
    hess : (m, 9, 9) float or None
        Per-triangle Hessians, N/mm.
    """
    # the angles of a flat interior vertex sum to 2π: Σ_c w (θ_flat − θ) with Σ θ_flat
    # per vertex = 2π, written as 2π Σ_v w_v − Σ_c w θ
    per_vertex = np.bincount(faces.reshape(-1), weights.reshape(-1)) / np.maximum(
        np.bincount(faces.reshape(-1)), 1
    )
    constant = 2 * np.pi * per_vertex.sum()
    energy, grad, hess = kn.gauss(x, faces, weights, _mode(hessian, grad_needed))
    return constant + energy, grad, hess if hessian else None


# --- rod fibres -------------------------------------------------------------------------


@dataclass(frozen=True)
class FibreRest:
    """Rest data of the rod fibres at one shrinkage.

    Attributes
    ----------
    weights : (f, 3) float
        ``w`` with ``F d = Σ_k w_k x_k``: the deformed image of the unit fibre direction
        ``d`` (flat frame), 1/mm × mm.
    ratio2 : (f,) float
        Squared rest stretch of the fibre (its shrink ratio squared).
    coefficient : (f,) float
        ``Y_f Ā h``, N·mm: the energy is ``coefficient / 2 · ε²``.
    """

    weights: FloatArray
    ratio2: FloatArray
    coefficient: FloatArray


def fibre_rest(
    flat: FloatArray,
    faces: IntArray,
    direction: FloatArray,
    ratio: FloatArray,
    thickness: FloatArray,
    modulus: FloatArray,
) -> FibreRest:
    """Fibre rest data for the triangles ``faces`` with unit flat directions.

    Parameters
    ----------
    flat : (n, 2) float
        Flat positions, mm.
    faces : (f, 3) int
    direction : (f, 2) float
        Unit fibre direction in the flat frame.
    ratio, thickness, modulus : (f,) float
        Shrink ratio, rest thickness (mm) and fibre modulus (MPa).
    """
    p = flat[faces]
    d_mat = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], axis=2)  # columns d1, d2
    c = np.linalg.solve(d_mat, direction[:, :, None])[:, :, 0]
    weights = np.column_stack([-c[:, 0] - c[:, 1], c[:, 0], c[:, 1]])
    area = 0.5 * np.abs(np.linalg.det(d_mat)) * ratio**2
    return FibreRest(weights, ratio**2, modulus * area * thickness)


def fibre_energy(
    x: FloatArray, faces: IntArray, rest: FibreRest, hessian: bool = True
) -> tuple[float, FloatArray, FloatArray | None]:
    """Axial energy of rod fibres, ``Σ Y_f Ā h ε² / 2``, ``ε = (|F d|² / r² − 1) / 2``.

    Parameters
    ----------
    x : (n, 3) float
        Positions, mm.
    faces : (f, 3) int
        The fibre triangles (as in :func:`fibre_rest`).
    rest
        From :func:`fibre_rest`.

    Returns
    -------
    energy
        N·mm.
    grad : (f, 9) float
        Per-triangle gradient blocks, N.
    hess : (f, 9, 9) float or None
        Exact per-triangle Hessians, N/mm.
    """
    w = rest.weights
    fd = np.einsum("fk,fkj->fj", w, x[faces])
    eps = 0.5 * (np.einsum("fj,fj->f", fd, fd) / rest.ratio2 - 1.0)
    c = rest.coefficient
    energy = float(0.5 * np.sum(c * eps**2))
    d_eps = (w[:, :, None] * fd[:, None, :]).reshape(-1, 9) / rest.ratio2[:, None]
    grad = (c * eps)[:, None] * d_eps
    if not hessian:
        return energy, grad, None
    ww = np.einsum("fk,fl->fkl", w, w) / rest.ratio2[:, None, None]
    d2_eps = np.einsum("fkl,ab->fkalb", ww, _I3).reshape(-1, 9, 9)
    hess = c[:, None, None] * (_outer(d_eps, d_eps) + eps[:, None, None] * d2_eps)
    return energy, grad, hess
