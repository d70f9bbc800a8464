"""Sparse symmetric positive definite factorisation shared by the registration and inverse solvers.

scipy's SuperLU in its symmetric mode: minimum-degree ordering on A'+A, no pivoting (the diagonal
of an SPD matrix is a safe pivot), so the factorisation keeps the symmetric sparsity pattern.
"""

from __future__ import annotations

import scipy.sparse as sp
from scipy.sparse.linalg import SuperLU, splu


def factor_spd(a: sp.spmatrix) -> SuperLU:
    """SuperLU factorisation of the sparse SPD matrix ``a`` (symmetric mode; ``.solve(b)`` solves)."""
    return splu(sp.csc_matrix(a), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True})
