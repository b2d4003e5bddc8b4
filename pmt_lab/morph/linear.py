"""
linear.py
---------

The Newton systems of the morph solver: one fixed sparse symmetric pattern (the
assembler's), six held coordinates, a diagonal shift, and a factorisation that says
whether the matrix is positive definite.

Two factorisations, the same answers to rounding:

* ``cholmod`` — CHOLMOD's supernodal Cholesky through cvxopt (the optional ``fast``
  extra; GPL-3 licensed, so it is not a required dependency). The symbolic analysis
  (CHOLMOD's own fill-reducing ordering) is done once per system; each matrix is a
  numeric refactorisation, which stops at the first non-positive pivot. On the
  accuracy table's meshes (~10⁴ unknowns) 19–20 ms against SuperLU's 75–110 ms.
* ``superlu`` — SciPy's SuperLU in symmetric mode with diagonal pivots, an LDLᵀ of the
  permuted matrix: positive definite exactly when every pivot is (Sylvester). The
  ordering is multiple minimum degree on the *vertex* graph (3 × 3 blocks), expanded to
  each vertex's three coordinates and found once per system: the fill of the scalar
  ordering, but a vertex's coordinates stay together in the supernodes (10.9 k
  unknowns: 110 → 78 ms).

``auto`` takes CHOLMOD when cvxopt is installed (:data:`AUTO_BACKEND` overrides that:
the tests run the solver on each backend).

A diagonal shift scales each diagonal entry by its own size, with a floor of
:data:`SHIFT_FLOOR` × the mean diagonal: a row whose diagonal is zero (a flat film has
no out-of-plane stiffness to second order at some vertices) is otherwise out of the
shift's reach, and no shift could make the matrix positive definite.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import SuperLU, splu

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)

#: Factorisation choices (:class:`SymmetricSystem`).
BACKENDS = ("auto", "cholmod", "superlu")
#: What ``auto`` means when set (``cholmod`` or ``superlu``); None: CHOLMOD when cvxopt
#: is installed, else SuperLU.
AUTO_BACKEND: str | None = None
#: Smallest diagonal entry a shift is scaled by, as a fraction of the mean |diagonal|.
SHIFT_FLOOR = 1e-8


class Factor(Protocol):
    """A factorisation of a Newton matrix."""

    @property
    def positive_definite(self) -> bool:
        """Whether the matrix is positive definite (else nothing can be solved)."""

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``A⁻¹ rhs`` for ``rhs`` of shape (n,)."""


class _LUFactor:
    """SuperLU's factors of ``P A Pᵀ`` (``P`` the system's ordering), or none."""

    def __init__(self, lu: SuperLU | None, order: IntArray) -> None:
        self.lu = lu
        self.order = order

    @property
    def positive_definite(self) -> bool:
        return self.lu is not None

    def solve(self, rhs: FloatArray) -> FloatArray:
        assert self.lu is not None
        out = np.empty_like(rhs)
        out[self.order] = self.lu.solve(rhs[self.order])
        return out


class _CholmodFactor:
    """CHOLMOD's factor (valid until the system's next factorisation), or none."""

    def __init__(self, factor: Any | None) -> None:
        self.factor = factor

    @property
    def positive_definite(self) -> bool:
        return self.factor is not None

    def solve(self, rhs: FloatArray) -> FloatArray:
        assert self.factor is not None
        from cvxopt import cholmod, matrix

        b = matrix(np.ascontiguousarray(rhs, dtype=np.float64))
        cholmod.solve(self.factor, b)
        return np.asarray(b, dtype=np.float64).reshape(-1)


def _symmetric_lu(matrix: sp.csc_matrix, ordering: str) -> SuperLU | None:
    """SuperLU in symmetric mode with diagonal pivots; ``None`` where a pivot is not
    positive (or the matrix is exactly singular)."""
    try:
        lu = splu(
            matrix,
            permc_spec=ordering,
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError:  # exactly singular
        return None
    if np.array_equal(lu.perm_r, lu.perm_c) and bool(np.all(lu.U.diagonal() > 0)):
        return lu
    return None


def block_ordering(indptr: IntArray, indices: IntArray, block: int) -> IntArray:
    """Fill-reducing elimination order (new position → old index), shape (n,).

    Multiple minimum degree (SuperLU's, on ``A + Aᵀ``) on the graph of the ``block`` ×
    ``block`` blocks, each block's unknowns kept together in their original order.

    Parameters
    ----------
    indptr : (n + 1,) int
    indices : (nnz,) int
        CSR pattern; ``n`` a multiple of ``block``.
    block
        Unknowns per block (3: the coordinates of a vertex).
    """
    n = len(indptr) - 1
    if n % block:
        raise ValueError(f"{n} unknowns are not whole blocks of {block}")
    nodes = n // block
    rows = np.repeat(np.arange(n), np.diff(indptr)) // block
    graph = sp.csr_matrix((np.ones(len(indices)), (rows, indices // block)), shape=(nodes, nodes))
    graph.sum_duplicates()
    # any symmetric positive-definite matrix on the graph serves: its Laplacian plus I
    graph.data[:] = -1.0
    degree = -np.asarray(graph.sum(axis=1)).ravel()
    laplacian = (graph + sp.diags(degree + 1.0)).tocsc()
    lu = splu(
        laplacian,
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )
    node_order = np.argsort(lu.perm_c)
    return np.asarray((block * node_order[:, None] + np.arange(block)).reshape(-1), dtype=np.int64)


class SymmetricSystem:
    """Gauged, shifted Newton systems on one CSR pattern.

    The ordering (or CHOLMOD's symbolic analysis) depends on the pattern only, so one
    system serves a whole solve; :meth:`hold` changes the held coordinates between
    continuation increments.

    Parameters
    ----------
    indptr : (n + 1,) int
    indices : (nnz,) int
        The CSR pattern (column indices, sorted within rows) of every matrix whose data
        is passed in; each row holds its diagonal entry.
    held : (k,) int, optional
        Coordinates held fixed (see :meth:`hold`); none by default.
    block
        Unknowns per vertex, kept together by SuperLU's ordering (:func:`block_ordering`).
    backend
        ``auto``, ``cholmod`` or ``superlu`` (module docstring); the one used is
        :attr:`backend`.
    """

    def __init__(
        self,
        indptr: IntArray,
        indices: IntArray,
        held: IntArray | None = None,
        block: int = 3,
        backend: str = "auto",
    ) -> None:
        self.n = len(indptr) - 1
        self.indptr = indptr
        self.indices = indices
        self._rows = np.repeat(np.arange(self.n), np.diff(indptr))
        self._on_diagonal = self._rows == indices
        self.diagonal = np.flatnonzero(self._on_diagonal)
        if len(self.diagonal) != self.n:
            raise ValueError("every row of the pattern must hold its diagonal entry")
        self.hold(np.zeros(0, dtype=np.int64) if held is None else held)
        self.backend = backend_name(backend)
        self.block = block
        self._other: Callable[[FloatArray], Factor] | None = None
        self._factorise: Callable[[FloatArray], Factor] = (
            _Cholmod(indptr, indices)
            if self.backend == "cholmod"
            else _SuperLU(indptr, indices, block)
        )

    def hold(self, held: IntArray) -> None:
        """Hold these coordinates (k,): their rows and columns become the unit matrix's
        (scaled to the mean diagonal, so pivots stay in range)."""
        is_held = np.zeros(self.n, dtype=bool)
        is_held[held] = True
        self.off = is_held[self._rows] | is_held[self.indices]
        self.held_diagonal = np.flatnonzero(self.off & self._on_diagonal)

    def gauged(self, data: FloatArray) -> FloatArray:
        """Matrix data (nnz,) with the held rows and columns replaced."""
        out = data.copy()
        scale = float(np.mean(np.abs(data[self.diagonal]))) or 1.0
        out[self.off] = 0.0
        out[self.held_diagonal] = scale
        return out

    def factor(self, data: FloatArray, shift: float = 0.0, other: bool = False) -> Factor:
        """Factorise ``A + shift · max(diag|A|, floor)`` for ``A`` with CSR data ``data``
        (nnz,); the floor is :data:`SHIFT_FLOOR` × the mean |diagonal|.

        ``other``: with the other backend (built on first use), for a matrix that the
        system's own backend could not factorise at any shift.
        """
        if shift != 0.0:
            data = data.copy()
            diagonal = np.abs(data[self.diagonal])
            floor = SHIFT_FLOOR * (float(np.mean(diagonal)) or 1.0)
            data[self.diagonal] += shift * np.maximum(diagonal, floor)
        if not other:
            return self._factorise(data)
        if self._other is None:
            self._other = (
                _SuperLU(self.indptr, self.indices, self.block)
                if self.backend == "cholmod"
                else _Cholmod(self.indptr, self.indices)
                if backend_available("cholmod")
                else self._factorise
            )
        return self._other(data)


def backend_name(backend: str) -> str:
    """``cholmod`` or ``superlu`` for ``auto``, ``cholmod`` or ``superlu``.

    Raises
    ------
    ValueError
        Unknown name, or ``cholmod`` without cvxopt.
    """
    if backend not in BACKENDS:
        raise ValueError(f"linear solver must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "auto" and AUTO_BACKEND is not None:
        backend = AUTO_BACKEND
    if backend == "superlu":
        return backend
    if not backend_available("cholmod"):
        if backend == "cholmod":
            raise ValueError("linear solver 'cholmod' needs cvxopt (pip install 'pmt-lab[fast]')")
        return "superlu"
    return "cholmod"


def backend_available(backend: str) -> bool:
    """Whether ``cholmod`` or ``superlu`` can run here (cvxopt installed for CHOLMOD)."""
    if backend != "cholmod":
        return True
    try:
        import cvxopt.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


class _SuperLU:
    """SuperLU on the matrix permuted once by :func:`block_ordering`."""

    def __init__(self, indptr: IntArray, indices: IntArray, block: int) -> None:
        n = len(indptr) - 1
        self.n = n
        self.order = block_ordering(indptr, indices, block)
        # CSR data -> data of the permuted matrix in CSC order
        position = np.arange(1, len(indices) + 1, dtype=np.float64)
        matrix = sp.csr_matrix((position, indices, indptr), shape=(n, n))
        permuted = matrix[self.order][:, self.order].tocsc()
        permuted.sort_indices()
        self._map = permuted.data.astype(np.int64) - 1
        self._indices = permuted.indices.astype(np.int64)
        self._indptr = permuted.indptr.astype(np.int64)

    def __call__(self, data: FloatArray) -> Factor:
        permuted = sp.csc_matrix(
            (data[self._map], self._indices, self._indptr), shape=(self.n, self.n)
        )
        return _LUFactor(_symmetric_lu(permuted, "NATURAL"), self.order)


class _Cholmod:
    """CHOLMOD numeric refactorisations of the lower triangle, one symbolic analysis."""

    def __init__(self, indptr: IntArray, indices: IntArray) -> None:
        from cvxopt import cholmod, matrix, spmatrix

        n = len(indptr) - 1
        rows = np.repeat(np.arange(n), np.diff(indptr))
        lower = np.flatnonzero(rows >= indices)
        # cvxopt stores column-compressed, sorted: read its order off the positions
        position = matrix((lower + 1).astype(np.float64))
        self.matrix = spmatrix(position, rows[lower].tolist(), indices[lower].tolist(), (n, n))
        self._map = np.asarray(self.matrix.V, dtype=np.float64).reshape(-1).astype(np.int64) - 1
        self.symbolic = cholmod.symbolic(self.matrix, uplo="L")

    def __call__(self, data: FloatArray) -> Factor:
        from cvxopt import cholmod, matrix

        self.matrix.V = matrix(data[self._map])
        try:
            cholmod.numeric(self.matrix, self.symbolic)
        except ArithmeticError:  # a non-positive pivot: not positive definite
            return _CholmodFactor(None)
        return _CholmodFactor(self.symbolic)
