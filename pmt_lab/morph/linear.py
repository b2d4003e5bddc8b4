"""
linear.py
---------

The Newton systems of the morph solver: one fixed sparse symmetric pattern (the
assembler's), six held coordinates, a diagonal shift, and a factorisation with an
inertia test.

Every Hessian of a film has the same sparsity pattern, so the fill-reducing ordering
(multiple minimum degree on ``A + Aᵀ``) is found once, at the first factorisation, and
every later matrix is permuted by a precomputed index map and factorised in that order:
the same elimination without recomputing the ordering and the CSR → CSC conversion.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import SuperLU, splu

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)


class Factor:
    """A factorisation of ``P A Pᵀ`` (``P`` the system's ordering), or of nothing.

    SuperLU in symmetric mode with diagonal pivots is an LDLᵀ of the permuted matrix:
    by Sylvester's law of inertia the matrix is positive definite exactly when every
    pivot is positive (rows and columns permuted alike).
    """

    def __init__(self, lu: SuperLU | None, order: IntArray | None) -> None:
        self.lu = lu
        self.order = order

    @property
    def positive_definite(self) -> bool:
        """All pivots positive."""
        return self.lu is not None

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``A⁻¹ rhs`` for ``rhs`` of shape (n,)."""
        assert self.lu is not None
        if self.order is None:
            return np.asarray(self.lu.solve(rhs))
        out = np.empty_like(rhs)
        out[self.order] = self.lu.solve(rhs[self.order])
        return out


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


class SymmetricSystem:
    """Gauged, shifted Newton systems on one CSR pattern.

    Parameters
    ----------
    indptr : (n + 1,) int
    indices : (nnz,) int
        The CSR pattern (column indices, sorted within rows) of every matrix whose data
        is passed in; each row holds its diagonal entry.
    held : (k,) int
        Coordinates held fixed: their rows and columns become the unit matrix's (scaled
        to the mean diagonal, so pivots stay in range).
    """

    def __init__(self, indptr: IntArray, indices: IntArray, held: IntArray) -> None:
        self.n = len(indptr) - 1
        self.indptr = indptr
        self.indices = indices
        rows = np.repeat(np.arange(self.n), np.diff(indptr))
        is_held = np.zeros(self.n, dtype=bool)
        is_held[held] = True
        self.off = is_held[rows] | is_held[indices]
        diag = rows == indices
        self.diagonal = np.flatnonzero(diag)
        if len(self.diagonal) != self.n:
            raise ValueError("every row of the pattern must hold its diagonal entry")
        self.held_diagonal = np.flatnonzero(self.off & diag)
        # ordering (new position -> old index) and the CSR data -> permuted CSC data map
        self._order: IntArray | None = None
        self._map: IntArray | None = None
        self._permuted: tuple[IntArray, IntArray] | None = None

    def gauged(self, data: FloatArray) -> FloatArray:
        """Matrix data (nnz,) with the held rows and columns replaced."""
        out = data.copy()
        scale = float(np.mean(np.abs(data[self.diagonal]))) or 1.0
        out[self.off] = 0.0
        out[self.held_diagonal] = scale
        return out

    def factor(self, data: FloatArray, shift: float = 0.0) -> Factor:
        """Factorise ``A + shift · diag|A|`` for ``A`` with CSR data ``data`` (nnz,)."""
        if shift != 0.0:
            data = data.copy()
            data[self.diagonal] += shift * np.abs(data[self.diagonal])
        if self._order is None:
            matrix = sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))
            lu = _symmetric_lu(matrix.tocsc(), "MMD_AT_PLUS_A")
            if lu is None:
                # no usable pivots to read the ordering from: factorise as is this time
                return Factor(None, None)
            self._set_order(np.argsort(lu.perm_c))
            return Factor(lu, None)
        assert self._map is not None and self._permuted is not None
        indices, indptr = self._permuted
        permuted = sp.csc_matrix((data[self._map], indices, indptr), shape=(self.n, self.n))
        return Factor(_symmetric_lu(permuted, "NATURAL"), self._order)

    def _set_order(self, order: IntArray) -> None:
        """Index map from CSR data to the data of the permuted matrix in CSC order."""
        position = np.arange(1, len(self.indices) + 1, dtype=np.float64)
        matrix = sp.csr_matrix((position, self.indices, self.indptr), shape=(self.n, self.n))
        permuted = matrix[order][:, order].tocsc()
        permuted.sort_indices()
        self._map = permuted.data.astype(np.int64) - 1
        self._permuted = (permuted.indices.astype(np.int64), permuted.indptr.astype(np.int64))
        self._order = order
        logger.debug("ordering fixed: %d unknowns, %d entries", self.n, len(self.indices))
