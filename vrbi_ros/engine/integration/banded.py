"""Banded Cholesky factorisation of a sparse symmetric positive-definite matrix.

The track-bridge matrices are banded by construction (nodes ordered along x), so
LAPACK's banded routines (dpbtrf / dpbtrs through scipy.linalg) factor once and
back-substitute in O(n b) per right-hand side.

dpbtrs substitutes one right-hand side at a time at a fixed cost per row (about the same
for a half-bandwidth of 3 as of 34).  For several right-hand sides SuperLU's substitution
with its LU factors of the same matrix (natural order and no pivoting, which an SPD
matrix does not need) is cheaper from ``MULTI_RHS`` columns on: :meth:`BandedSPDSolver.solve_multi`.
Both are exact; they differ only by round-off.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg.lapack import dpbtrs as _dpbtrs

#: from this many right-hand sides on, :meth:`BandedSPDSolver.solve_multi` is the faster (measured)
MULTI_RHS = 2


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
        self._superlu = None

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve A x = b for b of shape (n,) or (n, k) (LAPACK dpbtrs on the stored factor)."""
        x, info = _dpbtrs(self._factor, b, lower=0)
        if info != 0:
            raise ValueError(f"banded back-substitution failed (LAPACK info {info})")
        return x

    def solve_multi(self, b: np.ndarray) -> np.ndarray:
        """Solve A x = b for b of shape (n, k) by SuperLU (its LU factors computed on first
        use), cheaper than :meth:`solve` for k >= ``MULTI_RHS``; returns x in Fortran order."""
        if self._superlu is None:
            self._superlu = spla.splu(self._A, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                                      options={"SymmetricMode": True})
        return self._superlu.solve(b)
