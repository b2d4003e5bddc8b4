"""Compiled angle kernels against finite differences, and thread-count independence;
the Newton systems' reused ordering against a direct solve."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.sparse.linalg import spsolve

from pmt_lab.morph import kernels as kn
from pmt_lab.morph.linear import SymmetricSystem, backend_name, block_ordering

coords = arrays(np.float64, (4, 3), elements=st.floats(-2.0, 2.0, allow_nan=False))


def _central(fun: Any, x: Any, eps: float = 1e-6) -> Any:
    """Central differences of ``fun`` (array-valued) along each coordinate of ``x``."""
    flat = x.reshape(-1)
    cols = []
    for i in range(flat.size):
        step = np.zeros_like(flat)
        step[i] = eps
        cols.append(
            (fun((flat + step).reshape(x.shape)) - fun((flat - step).reshape(x.shape))) / (2 * eps)
        )
    return np.array(cols)


def _well_shaped_hinge(x: Any) -> bool:
    u, a, b = x[1] - x[0], x[2] - x[0], x[3] - x[0]
    lu = np.linalg.norm(u)
    if lu < 0.2:
        return False
    # each wing at least 0.2 from the hinge line, and the bend away from ±180°
    ha = np.linalg.norm(np.cross(u, a)) / lu
    hb = np.linalg.norm(np.cross(u, b)) / lu
    theta = kn.hinge_angles(x, np.array([[0, 1, 2, 3]]), kn.ENERGY)[0][0]
    return bool(ha > 0.2 and hb > 0.2 and abs(theta) < 2.6)


@settings(max_examples=60, deadline=None)
@given(coords)
def test_hinge_angle_derivatives_match_finite_differences(x: Any) -> None:
    assume(_well_shaped_hinge(x))
    hinge = np.array([[0, 1, 2, 3]])
    theta, grad, hess = kn.hinge_angles(x, hinge, kn.HESSIAN)
    g_fd = _central(lambda y: kn.hinge_angles(y, hinge, kn.ENERGY)[0], x)[:, 0]
    np.testing.assert_allclose(grad[0], g_fd, atol=1e-6 * max(1.0, np.abs(g_fd).max()))
    h_fd = _central(lambda y: kn.hinge_angles(y, hinge, kn.GRADIENT)[1][0], x)
    scale = max(1.0, np.abs(h_fd).max())
    np.testing.assert_allclose(hess[0], h_fd, atol=1e-5 * scale)
    # exactly symmetric Hessian, rigid motions in its null space
    np.testing.assert_array_equal(hess[0], hess[0].T)
    translation = np.tile(np.eye(3), (4, 1))
    assert np.abs(hess[0] @ translation).max() <= 1e-9 * scale
    assert np.abs(grad[0] @ translation).max() <= 1e-12 * max(1.0, np.abs(grad).max())


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (3, 3), elements=st.floats(-2.0, 2.0, allow_nan=False)))
def test_corner_angle_derivatives_match_finite_differences(x: Any) -> None:
    e1, e2 = x[1] - x[0], x[2] - x[0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2))
    longest = max(np.linalg.norm(e1), np.linalg.norm(e2), np.linalg.norm(x[2] - x[1]))
    assume(longest > 0.2 and area > 0.05 * longest**2)
    face = np.array([[0, 1, 2]])
    theta, grad, hess = kn.corner_angles(x, face, kn.HESSIAN)
    assert theta.sum() == pytest.approx(np.pi, abs=1e-12)
    g_fd = _central(lambda y: kn.corner_angles(y, face, kn.ENERGY)[0][0], x)
    np.testing.assert_allclose(grad[0].T, g_fd, atol=1e-6 * max(1.0, np.abs(g_fd).max()))
    for k in range(3):
        h_fd = _central(lambda y, k=k: kn.corner_angles(y, face, kn.GRADIENT)[1][0, k], x)
        np.testing.assert_allclose(hess[0, k], h_fd, atol=1e-5 * max(1.0, np.abs(h_fd).max()))
        np.testing.assert_array_equal(hess[0, k], hess[0, k].T)


def _random_elements(seed: int, count: int, width: int) -> tuple[Any, Any]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(300, 3))
    elements = np.array([rng.choice(300, width, replace=False) for _ in range(count)])
    return x, elements


def test_energies_are_weighted_angle_sums() -> None:
    x, hinge = _random_elements(1, 50, 4)
    _, faces = _random_elements(2, 40, 3)
    k = np.linspace(1.0, 2.0, 50)
    theta = kn.hinge_angles(x, hinge, kn.ENERGY)[0]
    energy, grad, hess = kn.bend(x, hinge, k, kn.HESSIAN)
    assert energy == pytest.approx(float(np.sum(k * theta**2)), rel=1e-13)
    _, g, h = kn.hinge_angles(x, hinge, kn.HESSIAN)
    np.testing.assert_allclose(grad, (2 * k * theta)[:, None] * g, rtol=1e-13, atol=1e-13)
    expected = 2 * k[:, None, None] * (g[:, :, None] * g[:, None, :] + theta[:, None, None] * h)
    np.testing.assert_allclose(hess, expected, rtol=1e-12, atol=1e-10)
    w = np.linspace(0.5, 1.5, 120).reshape(40, 3)
    angles, cg, ch = kn.corner_angles(x, faces, kn.HESSIAN)
    e2, g2, h2 = kn.gauss(x, faces, w, kn.HESSIAN)
    assert e2 == pytest.approx(-float(np.sum(w * angles)), rel=1e-13)
    np.testing.assert_allclose(g2, -np.einsum("mc,mci->mi", w, cg), atol=1e-12)
    np.testing.assert_allclose(h2, -np.einsum("mc,mcij->mij", w, ch), atol=1e-11)
    # modes that skip work leave those outputs empty
    assert kn.bend(x, hinge, k, kn.ENERGY)[1].shape == (0, 12)
    assert kn.gauss(x, faces, w, kn.GRADIENT)[2].shape == (0, 9, 9)
    assert kn.bend(x, hinge[:0], k[:0], kn.HESSIAN)[0] == 0.0


def test_results_do_not_depend_on_the_thread_count() -> None:
    count = 3 * kn.CHUNK + 17  # several chunks, one partial
    x, hinge = _random_elements(3, count, 4)
    _, faces = _random_elements(4, count, 3)
    k = np.linspace(1.0, 2.0, count)
    w = np.ones((count, 3))
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = (kn.bend(x, hinge, k, kn.HESSIAN), kn.gauss(x, faces, w, kn.HESSIAN))
    finally:
        numba.set_num_threads(threads)
    many = (kn.bend(x, hinge, k, kn.HESSIAN), kn.gauss(x, faces, w, kn.HESSIAN))
    for a, b in zip(one, many, strict=True):
        assert a[0] == b[0]
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[2], b[2])


def _laplacian_system(n: int) -> sp.csr_matrix:
    """A symmetric positive-definite 2D grid Laplacian (n² unknowns) plus identity."""
    one = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    eye = sp.eye(n)
    return sp.csr_matrix(sp.kron(one, eye) + sp.kron(eye, one) + sp.eye(n * n))


BACKENDS = [
    "superlu",
    pytest.param(
        "cholmod",
        marks=pytest.mark.skipif(backend_name("auto") != "cholmod", reason="cvxopt not installed"),
    ),
]


@pytest.mark.parametrize("backend", BACKENDS)
def test_factorisations_solve_like_a_direct_solve(backend: str) -> None:
    a = _laplacian_system(12)
    a.sort_indices()
    rng = np.random.default_rng(0)
    held = np.array([0, 5])
    system = SymmetricSystem(
        a.indptr.astype(np.int64), a.indices.astype(np.int64), held, block=1, backend=backend
    )
    assert system.backend == backend
    for trial in range(3):  # one ordering serves every matrix of the pattern
        values = a.copy()
        values.data = values.data * (1.0 + 0.1 * trial)
        data = system.gauged(values.data)
        factor = system.factor(data)
        assert factor.positive_definite
        rhs = rng.normal(size=a.shape[0])
        rhs[held] = 0.0
        expected = spsolve(sp.csr_matrix((data, a.indices, a.indptr)).tocsc(), rhs)
        np.testing.assert_allclose(factor.solve(rhs), expected, rtol=1e-10, atol=1e-12)
        assert np.all(factor.solve(rhs)[held] == 0.0)
    # an indefinite matrix is refused; a large enough shift makes it definite
    on_diagonal = a.indices == np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))
    indefinite = np.where(on_diagonal, -1.0, a.data)
    assert not system.factor(indefinite).positive_definite
    shifted = system.factor(indefinite, 10.0)  # a refusal leaves the system usable
    assert shifted.positive_definite
    expected_matrix = sp.csr_matrix((np.where(on_diagonal, 9.0, a.data), a.indices, a.indptr))
    np.testing.assert_allclose(
        shifted.solve(rhs), spsolve(expected_matrix.tocsc(), rhs), rtol=1e-10, atol=1e-12
    )


def test_unknown_or_missing_backend_is_refused() -> None:
    with pytest.raises(ValueError, match="one of auto, cholmod, superlu"):
        backend_name("umfpack")
    assert backend_name("superlu") == "superlu"


def test_pattern_without_a_diagonal_entry_is_refused() -> None:
    a = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 2.0]]))
    with pytest.raises(ValueError, match="diagonal"):
        SymmetricSystem(
            a.indptr.astype(np.int64), a.indices.astype(np.int64), np.array([], dtype=np.int64)
        )


def test_block_ordering_keeps_a_vertex_together_and_refuses_partial_blocks() -> None:
    a = sp.csr_matrix(sp.kron(_laplacian_system(5), np.ones((3, 3))))
    a.sort_indices()
    order = block_ordering(a.indptr.astype(np.int64), a.indices.astype(np.int64), 3)
    assert sorted(order) == list(range(a.shape[0]))
    blocks = order.reshape(-1, 3)
    np.testing.assert_array_equal(blocks - blocks[:, :1], np.tile([0, 1, 2], (len(blocks), 1)))
    assert np.all(blocks[:, 0] % 3 == 0)
    with pytest.raises(ValueError, match="whole blocks"):
        block_ordering(a.indptr[:-1].astype(np.int64), a.indices.astype(np.int64), 3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_shift_reaches_a_zero_diagonal(backend: str) -> None:
    """A row with a zero diagonal (a flat film's out-of-plane coordinate with nothing
    bending it yet) is not positive definite; a shift scaled by the diagonal alone
    could never change that, the floored shift does."""
    a = sp.csr_matrix(sp.kron(_laplacian_system(4), np.eye(3)))
    a.sort_indices()
    system = SymmetricSystem(a.indptr.astype(np.int64), a.indices.astype(np.int64), backend=backend)
    data = a.data.copy()
    row = 7
    lo, hi = a.indptr[row], a.indptr[row + 1]
    data[lo:hi] = 0.0  # row and column 7 empty: singular
    column = a.indices == row
    data[column] = 0.0
    assert not system.factor(data).positive_definite
    factor = system.factor(data, 1e-6)
    assert factor.positive_definite
    # the other backend gives the same answer
    rhs = np.ones(a.shape[0])
    rhs[row] = 0.0
    np.testing.assert_allclose(
        system.factor(data, 1e-6, other=True).solve(rhs), factor.solve(rhs), rtol=1e-8
    )
