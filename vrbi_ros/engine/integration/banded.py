"""Banded Cholesky factorisation of a sparse symmetric positive-definite matrix.

The track-bridge matrices are banded by construction (nodes ordered along x), so
LAPACK's banded routines (dpbtrf / dpbtrs through scipy.linalg) factor once and
back-substitute in O(n b) per right-hand side.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.linalg.lapack import dpbtrs as _dpbtrs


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
        ab = to_upper_banded(sp.csr_matrix(A))
        self.bandwidth = ab.shape[0] - 1
        try:
            self._factor = sla.cholesky_banded(ab, lower=False, check_finite=True)
        except np.linalg.LinAlgError as exc:
            raise ValueError(f"matrix is not positive definite ({exc})") from None

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve A x = b for b of shape (n,) or (n, k) (LAPACK dpbtrs on the stored factor)."""
        x, info = _dpbtrs(self._factor, b, lower=0)
        if info != 0:
            raise ValueError(f"banded back-substitution failed (LAPACK info {info})")
        return x

