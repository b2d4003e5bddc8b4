"""
kernels.py
----------

Compiled per-element kernels of the two angle-based bending terms: the hinge bend angle
and the triangle corner angle, each with its exact gradient and Hessian, and the
energies built on them (``Σ k θ²`` over hinges, ``−Σ w θ`` over corners).

The formulas are those documented in :mod:`pmt_lab.morph.energy`; here they are
evaluated element by element in compiled loops (numba) instead of as batched array
expressions, which allocated some thirty (e, 12, 12) temporaries per Hessian. Elements
are split over the machine's cores in fixed chunks; per-element energies are summed
afterwards in element order, so results do not depend on the number of threads.

Every kernel takes ``mode``: :data:`ENERGY` (values only), :data:`GRADIENT` or
:data:`HESSIAN` (values, gradients and Hessians). Outputs that the mode does not fill
are left as allocated (zeros).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)

ENERGY = 0
GRADIENT = 1
HESSIAN = 2

_F = TypeVar("_F", bound=Callable[..., Any])


def _compiled(parallel: bool = False) -> Callable[[_F], _F]:
    """``numba.njit`` with an on-disk cache (compiled once per machine), typed for mypy."""

    def wrap(func: _F) -> _F:
        return cast(_F, numba.njit(cache=True, parallel=parallel, error_model="numpy")(func))

    return wrap


#: Elements per work chunk of the parallel loops.
CHUNK = 512


@_compiled()
def _cross(p: FloatArray, q: FloatArray, out: FloatArray, at: int) -> None:
    out[at] = p[1] * q[2] - p[2] * q[1]
    out[at + 1] = p[2] * q[0] - p[0] * q[2]
    out[at + 2] = p[0] * q[1] - p[1] * q[0]


@_compiled()
def _skew_into(v: FloatArray, out: FloatArray, r: int, c: int, sign: float) -> None:
    """``out[r:r+3, c:c+3] = sign [v]×`` (the cross-product matrix, ``[v]× w = v × w``)."""
    out[r, c + 1] = -sign * v[2]
    out[r, c + 2] = sign * v[1]
    out[r + 1, c] = sign * v[2]
    out[r + 1, c + 2] = -sign * v[0]
    out[r + 2, c] = -sign * v[1]
    out[r + 2, c + 1] = sign * v[0]


@_compiled()
def _vertex_gradient(local: FloatArray, coef: FloatArray, out: FloatArray) -> None:
    """``out[3v + c] = Σ_p coef[v, p] local[3p + c]``: a gradient in edge vectors (3 per
    edge) as one in vertex positions, for edges ``e_p = Σ_v coef[v, p] x_v``."""
    for v in range(coef.shape[0]):
        for c in range(3):
            acc = 0.0
            for p in range(coef.shape[1]):
                if coef[v, p] != 0.0:
                    acc += coef[v, p] * local[3 * p + c]
            out[3 * v + c] = acc


@_compiled()
def _vertex_hessian(local: FloatArray, coef: FloatArray, out: FloatArray) -> None:
    """``out = Cᵀ sym(local) C`` for the same edge map as :func:`_vertex_gradient`, with
    ``sym`` the symmetric part: the upper triangle is computed and mirrored, so ``out``
    is exactly symmetric."""
    count = coef.shape[0]
    edges = coef.shape[1]
    for v in range(count):
        for w in range(v, count):
            for c in range(3):
                for d in range(3):
                    if w == v and d < c:
                        continue
                    acc = 0.0
                    for p in range(edges):
                        cv = coef[v, p]
                        if cv == 0.0:
                            continue
                        for q in range(edges):
                            cw = coef[w, q]
                            if cw == 0.0:
                                continue
                            sym = 0.5 * (local[3 * p + c, 3 * q + d] + local[3 * q + d, 3 * p + c])
                            acc += cv * cw * sym
                    out[3 * v + c, 3 * w + d] = acc
                    out[3 * w + d, 3 * v + c] = acc


# --- hinge bend angle ---------------------------------------------------------------------

#: (u, a, b) in terms of the hinge vertices (i, j, k, l): u = x_j − x_i, a = x_k − x_i,
#: b = x_l − x_i. Row = vertex, column = which of u, a, b.
_HINGE_MAP = np.array([[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
#: (a, b) of a corner in terms of (x_v, x_nxt, x_prv): a = x_nxt − x_v, b = x_prv − x_v.
_CORNER_MAP = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])


@_compiled()
def _hinge_local(
    x: FloatArray,
    i: int,
    j: int,
    k: int,
    l: int,  # noqa: E741 - the hinge's fourth vertex, as in the literature
    mode: int,
    s: FloatArray,
    g12: FloatArray,
    h12: FloatArray,
) -> float:
    """Bend angle of one hinge; with ``mode`` ≥ 1 its gradient into ``g12`` (12,), with
    ``mode`` 2 its Hessian into ``h12`` (12, 12). ``s`` is scratch, (9, 40)."""
    u = s[0, 0:3]
    a = s[0, 3:6]
    b = s[0, 6:9]
    for c in range(3):
        u[c] = x[j, c] - x[i, c]
        a[c] = x[k, c] - x[i, c]
        b[c] = x[l, c] - x[i, c]
    ua = u[0] * a[0] + u[1] * a[1] + u[2] * a[2]
    ub = u[0] * b[0] + u[1] * b[1] + u[2] * b[2]
    ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    big_x = ub * ua - uu * ab
    gdet = s[1, 0:9]
    _cross(a, b, gdet, 0)
    det = u[0] * gdet[0] + u[1] * gdet[1] + u[2] * gdet[2]
    n = np.sqrt(uu)
    big_y = -n * det
    theta = np.arctan2(big_y, big_x)
    if mode == 0:
        return float(theta)
    _cross(b, u, gdet, 3)
    _cross(u, a, gdet, 6)
    gx = s[2, 0:9]
    gn = s[3, 0:9]
    gy = s[4, 0:9]
    num = s[5, 0:9]
    for c in range(3):
        gx[c] = b[c] * ua + a[c] * ub - 2.0 * u[c] * ab
        gx[3 + c] = u[c] * ub - b[c] * uu
        gx[6 + c] = u[c] * ua - a[c] * uu
        gn[c] = u[c] / n
        gn[3 + c] = 0.0
        gn[6 + c] = 0.0
    rho = big_x * big_x + big_y * big_y
    for p in range(9):
        gy[p] = -(det * gn[p] + n * gdet[p])
        num[p] = big_x * gy[p] - big_y * gx[p]
    _vertex_gradient(num, _HINGE_MAP, g12)
    for p in range(12):
        g12[p] /= rho
    if mode == 1:
        return float(theta)
    hx = s[:, 9:18]
    hd = s[:, 18:27]
    ht = s[:, 27:36]
    for p in range(9):
        for q in range(9):
            hx[p, q] = 0.0
            hd[p, q] = 0.0
    for p in range(3):
        for q in range(3):
            eye = 1.0 if p == q else 0.0
            hx[p, q] = b[p] * a[q] + a[p] * b[q] - 2.0 * ab * eye
            hx[p, 3 + q] = b[p] * u[q] + ub * eye - 2.0 * u[p] * b[q]
            hx[p, 6 + q] = ua * eye + a[p] * u[q] - 2.0 * u[p] * a[q]
            hx[3 + p, 6 + q] = u[p] * u[q] - uu * eye
            hx[3 + q, p] = hx[p, 3 + q]
            hx[6 + q, p] = hx[p, 6 + q]
            hx[6 + q, 3 + p] = hx[3 + p, 6 + q]
    # second derivatives of det = u · (a × b)
    _skew_into(b, hd, 0, 3, -1.0)
    _skew_into(a, hd, 0, 6, 1.0)
    _skew_into(u, hd, 3, 6, -1.0)
    for p in range(3):
        for q in range(3):
            hd[3 + q, p] = hd[p, 3 + q]
            hd[6 + q, p] = hd[p, 6 + q]
            hd[6 + q, 3 + p] = hd[3 + p, 6 + q]
    for p in range(9):
        for q in range(9):
            # hy = −(det hn + gn gdetᵀ + gdet gnᵀ + n hd), hn = (I − ûûᵀ)/n on the u block
            hn = 0.0
            if p < 3 and q < 3:
                hn = ((1.0 if p == q else 0.0) - u[p] * u[q] / uu) / n
            hy = -(det * hn + gn[p] * gdet[q] + gdet[p] * gn[q] + n * hd[p, q])
            first = big_x * hy - big_y * hx[p, q] + gx[p] * gy[q] - gy[p] * gx[q]
            second = num[p] * (2.0 * big_x * gx[q] + 2.0 * big_y * gy[q])
            ht[p, q] = first / rho - second / (rho * rho)
    _vertex_hessian(ht, _HINGE_MAP, h12)
    return float(theta)


@_compiled(parallel=True)
def _hinge_angles(
    x: FloatArray, hinge: IntArray, mode: int, theta: FloatArray, grad: FloatArray, hess: FloatArray
) -> None:
    e = hinge.shape[0]
    chunks = (e + CHUNK - 1) // CHUNK
    for ch in numba.prange(chunks):
        s = np.empty((9, 40))
        g12 = np.empty(12)
        h12 = np.empty((12, 12))
        for h in range(ch * CHUNK, min(e, (ch + 1) * CHUNK)):
            i, j, k, l = hinge[h, 0], hinge[h, 1], hinge[h, 2], hinge[h, 3]  # noqa: E741
            theta[h] = _hinge_local(x, i, j, k, l, mode, s, g12, h12)
            if mode >= 1:
                grad[h, :] = g12
            if mode == 2:
                hess[h, :, :] = h12


@_compiled(parallel=True)
def _bend(
    x: FloatArray,
    hinge: IntArray,
    stiffness: FloatArray,
    mode: int,
    energy: FloatArray,
    grad: FloatArray,
    hess: FloatArray,
) -> None:
    e = hinge.shape[0]
    chunks = (e + CHUNK - 1) // CHUNK
    for ch in numba.prange(chunks):
        s = np.empty((9, 40))
        g12 = np.empty(12)
        h12 = np.empty((12, 12))
        for h in range(ch * CHUNK, min(e, (ch + 1) * CHUNK)):
            i, j, k, l = hinge[h, 0], hinge[h, 1], hinge[h, 2], hinge[h, 3]  # noqa: E741
            t = _hinge_local(x, i, j, k, l, mode, s, g12, h12)
            kh = stiffness[h]
            energy[h] = kh * t * t
            if mode >= 1:
                for p in range(12):
                    grad[h, p] = 2.0 * kh * t * g12[p]
            if mode == 2:
                for p in range(12):
                    for q in range(12):
                        hess[h, p, q] = 2.0 * kh * (g12[p] * g12[q] + t * h12[p, q])


# --- triangle corner angles ---------------------------------------------------------------


@_compiled()
def _corner_local(
    x: FloatArray,
    v: int,
    nxt: int,
    prv: int,
    mode: int,
    s: FloatArray,
    g9: FloatArray,
    h9: FloatArray,
) -> float:
    """Interior angle at vertex ``v`` of the triangle (v, nxt, prv); with ``mode`` ≥ 1
    its gradient into ``g9`` (9,) and with ``mode`` 2 its Hessian into ``h9`` (9, 9), in
    the order (x_v, x_nxt, x_prv). ``s`` is scratch, (6, 40)."""
    a = s[0, 0:3]
    b = s[0, 3:6]
    nv = s[0, 6:9]
    for c in range(3):
        a[c] = x[nxt, c] - x[v, c]
        b[c] = x[prv, c] - x[v, c]
    _cross(a, b, nv, 0)
    sn = np.sqrt(nv[0] * nv[0] + nv[1] * nv[1] + nv[2] * nv[2])
    cs = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    theta = np.arctan2(sn, cs)
    if mode == 0:
        return float(theta)
    safe = max(sn, 1e-300)
    gs = s[1, 0:6]
    gc = s[1, 6:12]
    num = s[1, 12:18]
    _cross(b, nv, gs, 0)
    _cross(nv, a, gs, 3)
    rho = sn * sn + cs * cs
    for p in range(3):
        gs[p] /= safe
        gs[3 + p] /= safe
        gc[p] = b[p]
        gc[3 + p] = a[p]
    for p in range(6):
        num[p] = cs * gs[p] - sn * gc[p]
    g_ab = s[5, 0:6]
    for p in range(6):
        g_ab[p] = num[p] / rho
    _vertex_gradient(g_ab, _CORNER_MAP, g9)
    if mode == 1:
        return float(theta)
    # jn = dn/d(a, b) = [−[b]×, [a]×] (3, 6); d²n_i/da_j db_k = ε_ijk
    jn = s[2:5, 0:6]
    for p in range(3):
        for q in range(6):
            jn[p, q] = 0.0
    _skew_into(b, jn, 0, 0, -1.0)
    _skew_into(a, jn, 0, 3, 1.0)
    hab = s[:, 18:24]
    for p in range(6):
        for q in range(6):
            jtj = jn[0, p] * jn[0, q] + jn[1, p] * jn[1, q] + jn[2, p] * jn[2, q]
            d2n = 0.0
            if p < 3 and q >= 3:
                # Σ_i n_i ε_{i p (q−3)}
                r = q - 3
                if p != r:
                    o = 3 - p - r
                    d2n = nv[o] if (p - o) % 3 == 1 else -nv[o]  # ε_{o p r}
            elif p >= 3 and q < 3:
                r = p - 3
                if q != r:
                    o = 3 - q - r
                    d2n = nv[o] if (q - o) % 3 == 1 else -nv[o]  # ε_{o q r}
            hs = (jtj + d2n) / safe - gs[p] * gs[q] / safe
            d2dot = 1.0 if (p < 3) != (q < 3) and (p % 3) == (q % 3) else 0.0
            hab[p, q] = (cs * hs - sn * d2dot + gc[p] * gs[q] - gs[p] * gc[q]) / rho - num[p] * (
                2.0 * sn * gs[q] + 2.0 * cs * gc[q]
            ) / (rho * rho)
    _vertex_hessian(hab, _CORNER_MAP, h9)
    return float(theta)


@_compiled()
def _add_corner(
    k: int,
    scale: float,
    mode: int,
    g9: FloatArray,
    h9: FloatArray,
    grad: FloatArray,
    hess: FloatArray,
) -> None:
    """Add ``scale`` × corner ``k``'s gradient (and, in mode 2, Hessian) — in the corner's
    order (x_v, x_nxt, x_prv) — to a triangle's (9,) and (9, 9) blocks in its own vertex
    order: the corner's local vertex i is the triangle's vertex (k + i) % 3."""
    for i in range(3):
        ti = (k + i) % 3
        for c in range(3):
            grad[3 * ti + c] += scale * g9[3 * i + c]
            if mode == 2:
                for j in range(3):
                    tj = (k + j) % 3
                    for d in range(3):
                        hess[3 * ti + c, 3 * tj + d] += scale * h9[3 * i + c, 3 * j + d]


@_compiled(parallel=True)
def _corner_angles(
    x: FloatArray, faces: IntArray, mode: int, theta: FloatArray, grad: FloatArray, hess: FloatArray
) -> None:
    m = faces.shape[0]
    chunks = (m + CHUNK - 1) // CHUNK
    for ch in numba.prange(chunks):
        s = np.empty((6, 40))
        g9 = np.empty(9)
        h9 = np.empty((9, 9))
        for f in range(ch * CHUNK, min(m, (ch + 1) * CHUNK)):
            for k in range(3):
                v, nxt, prv = faces[f, k], faces[f, (k + 1) % 3], faces[f, (k + 2) % 3]
                theta[f, k] = _corner_local(x, v, nxt, prv, mode, s, g9, h9)
                if mode >= 1:
                    _add_corner(k, 1.0, mode, g9, h9, grad[f, k], hess[f, k] if mode == 2 else h9)


@_compiled(parallel=True)
def _gauss(
    x: FloatArray,
    faces: IntArray,
    weights: FloatArray,
    mode: int,
    energy: FloatArray,
    grad: FloatArray,
    hess: FloatArray,
) -> None:
    m = faces.shape[0]
    chunks = (m + CHUNK - 1) // CHUNK
    for ch in numba.prange(chunks):
        s = np.empty((6, 40))
        g9 = np.empty(9)
        h9 = np.empty((9, 9))
        for f in range(ch * CHUNK, min(m, (ch + 1) * CHUNK)):
            total = 0.0
            if mode >= 1:
                grad[f, :] = 0.0
            if mode == 2:
                hess[f, :, :] = 0.0
            for k in range(3):
                v, nxt, prv = faces[f, k], faces[f, (k + 1) % 3], faces[f, (k + 2) % 3]
                w = weights[f, k]
                t = _corner_local(x, v, nxt, prv, mode, s, g9, h9)
                total -= w * t
                if mode >= 1:
                    _add_corner(k, -w, mode, g9, h9, grad[f], hess[f] if mode == 2 else h9)
            energy[f] = total


# --- typed entry points -------------------------------------------------------------------


def _outputs(count: int, shape: tuple[int, ...], mode: int) -> tuple[FloatArray, FloatArray]:
    hess_shape = (*shape, shape[-1])
    grad = np.zeros((count if mode >= GRADIENT else 0, *shape))
    hess = np.zeros((count if mode == HESSIAN else 0, *hess_shape))
    return grad, hess


def hinge_angles(
    x: FloatArray, hinge: IntArray, mode: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Bend angle of every hinge (e,), radians, its gradient (e, 12), 1/mm, and its
    Hessian (e, 12, 12), 1/mm² (empty where ``mode`` does not ask for them)."""
    theta = np.empty(len(hinge))
    grad, hess = _outputs(len(hinge), (12,), mode)
    if len(hinge):
        _hinge_angles(_positions(x), _indices(hinge), mode, theta, grad, hess)
    return theta, grad, hess


def bend(
    x: FloatArray, hinge: IntArray, stiffness: FloatArray, mode: int
) -> tuple[float, FloatArray, FloatArray]:
    """``Σ k θ²`` (N·mm) with per-hinge gradients (e, 12), N, and Hessians (e, 12, 12),
    N/mm."""
    energy = np.empty(len(hinge))
    grad, hess = _outputs(len(hinge), (12,), mode)
    if len(hinge):
        k = np.ascontiguousarray(stiffness, dtype=np.float64)
        _bend(_positions(x), _indices(hinge), k, mode, energy, grad, hess)
    return float(np.sum(energy)), grad, hess


def corner_angles(
    x: FloatArray, faces: IntArray, mode: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Interior angle of every triangle corner (m, 3), radians, with gradients
    (m, 3, 9), 1/mm, and Hessians (m, 3, 9, 9), 1/mm², in the triangle's vertex order."""
    theta = np.empty((len(faces), 3))
    grad, hess = _outputs(len(faces), (3, 9), mode)
    if len(faces):
        _corner_angles(_positions(x), _indices(faces), mode, theta, grad, hess)
    return theta, grad, hess


def gauss(
    x: FloatArray, faces: IntArray, weights: FloatArray, mode: int
) -> tuple[float, FloatArray, FloatArray]:
    """``−Σ_corners w θ`` (N·mm) with per-triangle gradients (m, 9), N, and Hessians
    (m, 9, 9), N/mm."""
    energy = np.empty(len(faces))
    grad, hess = _outputs(len(faces), (9,), mode)
    if len(faces):
        w = np.ascontiguousarray(weights, dtype=np.float64)
        _gauss(_positions(x), _indices(faces), w, mode, energy, grad, hess)
    return float(np.sum(energy)), grad, hess


def _positions(x: FloatArray) -> FloatArray:
    return np.ascontiguousarray(x, dtype=np.float64)


def _indices(elements: IntArray) -> IntArray:
    return np.ascontiguousarray(elements, dtype=np.int64)
