"""Banded Cholesky factorisation of a sparse symmetric positive-definite matrix.

The track-bridge matrices are banded by construction (nodes ordered along x), so
LAPACK's banded routines (dpbtrf / dpbtrs through scipy.linalg) factor once and
back-substitute in O(n b) per right-hand side.

dpbtrs substitutes one right-hand side at a time at a fixed cost per row (about the same
for a half-bandwidth of 3 as of 34): :meth:`BandedSPDSolver.solve`.  The track-bridge
factor is sparse within its band (its profile: 27 757 of 151 920 band entries of the
15-car map's K_bar are not zero), and a tenth of its entries are so small that their
products with the solution underflow to subnormal numbers, which cost the CPU about a
hundred times a normal product.  :meth:`BandedSPDSolver.solve_multi` therefore
substitutes with the factor's entries only, in one compiled pass over several
right-hand sides at once (:func:`.kernels.cholesky_solve`, cheaper than dpbtrs from one
column on), after dropping the entries
that are negligible at double precision: U[i, j] with |U[i, j]| / sqrt(A[j, j]) below
``DROP`` (the factor of the diagonally scaled matrix D A D, D = diag(A)^-1/2, whose
entries are at most 1).  That changes the scaled matrix by less than about 1e-29 per
entry, so the solution by less than cond(D A D) 1e-29 relative, below round-off for any
condition number under 1e13.  Both solves are exact; they differ only by round-off.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.linalg.lapack import dpbtrs as _dpbtrs

from .kernels import cholesky_solve

#: from this many right-hand sides on, :meth:`BandedSPDSolver.solve_multi` is the faster (measured:
#: for the 15-car map's K_bar, 80 us against dpbtrs's 230 us for one column)
MULTI_RHS = 1
#: factor entries below this size (of the scaled factor, entries <= 1) are dropped by solve_multi
DROP = 1e-30


def to_upper_banded(A: sp.spmatrix) -> np.ndarray:
    """Upper banded storage ``ab[u + i - j, j] = A[i, j]`` (i <= j) of a symmetric sparse matrix."""
    coo = sp.triu(A).tocoo()
    u = int((coo.col - coo.row).max()) if coo.nnz else 0
    ab = np.zeros((u + 1, A.shape[0]))
    ab[u + coo.row - coo.col, coo.col] = coo.data
    return ab


class BandedSPDSolver:
    """Factor a symmetric positive-definite sparse matrix once; solve many right-hand sides.

    Parameters
    ----------
    A : sparse (n, n), symmetric positive definite.

    Raises
    ------
    ValueError
        If A is not square or not positive definite (naming the leading minor that failed).
    """

    def __init__(self, A: sp.spmatrix):
        if A.shape[0] != A.shape[1]:
            raise ValueError(f"matrix must be square, got shape {A.shape}")
        self.n = A.shape[0]
        self._A = sp.csc_matrix(A)
        ab = to_upper_banded(self._A)
        self.bandwidth = ab.shape[0] - 1
        try:
            self._factor = sla.cholesky_banded(ab, lower=False, check_finite=True)
        except np.linalg.LinAlgError as exc:
            raise ValueError(f"matrix is not positive definite ({exc})") from None
        self._triangles = None

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve A x = b for b of shape (n,) or (n, k) (LAPACK dpbtrs on the stored factor)."""
        x, info = _dpbtrs(self._factor, b, lower=0)
        if info != 0:
            raise ValueError(f"banded back-substitution failed (LAPACK info {info})")
        return x

    def solve_multi(self, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Solve A x = b for b of shape (n, k) or (n,) by substitution with the factor's
        non-negligible entries (module docstring), all columns in one pass; cheaper than
        :meth:`solve` for k >= ``MULTI_RHS``.  Returns x (n, k) C-ordered (or (n,)), written
        into ``out`` (n, k) C-ordered if given (it may not share memory with b)."""
        if self._triangles is None:
            self._triangles = self._sparse_factor()
        b = np.asarray(b, dtype=float)
        b2 = np.ascontiguousarray(b.reshape(self.n, -1))
        x = np.empty_like(b2) if out is None else out.reshape(b2.shape)
        if not x.flags.c_contiguous:
            raise ValueError("solve_multi: out must be C-ordered (n, k)")
        cholesky_solve(*self._triangles, b2, x)
        return x.reshape(b.shape)

    def _sparse_factor(self) -> tuple:
        """The factor U (A = U^T U) without its negligible entries: CSR of its strict lower
        transpose and strict upper part (unsigned 32-bit indices: a compiled loop indexing
        with signed integers checks every index for Python's negative wrap-around, which made
        the substitution take 55 us instead of 30 on the default train's 4859 rows), and 1 /
        diag(U)."""
        f = self._factor
        u = f.shape[0] - 1
        scale = np.sqrt(self._A.diagonal())
        t, j = np.nonzero(np.abs(f[:u]) > DROP * scale[None, :])          # U[j - u + t, j]
        i = j - u + t
        upper = sp.csr_matrix((f[t, j], (i, j)), shape=(self.n, self.n))
        lower = upper.T.tocsr()
        out = []
        for m in (lower, upper):
            m.sort_indices()
            out += [m.indptr.astype(np.uint32), m.indices.astype(np.uint32), np.ascontiguousarray(m.data)]
        return tuple(out) + (1.0 / f[u],)
