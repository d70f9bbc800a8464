"""Sparse symmetric positive definite factorisations shared by the registration and inverse solvers.

* :func:`factor_spd`: scipy's SuperLU in its symmetric mode: minimum-degree ordering on A'+A, no
  pivoting (the diagonal of an SPD matrix is a safe pivot), so the factorisation keeps the
  symmetric sparsity pattern.
* :class:`LowerCSC` and :class:`SpdSolver`: repeated solves with matrices that share a few
  sparsity patterns (the inverse tracker's effective metric): CHOLMOD's supernodal Cholesky through
  the optional ``cvxopt``, keeping the symbolic analysis (ordering, elimination tree) per pattern,
  or SuperLU without it.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import SuperLU, splu

FACTOR_BACKENDS = ("auto", "cholmod", "splu")


class NotPositiveDefinite(ValueError):
    """The Cholesky factorisation met a non-positive pivot."""


def factor_spd(a: sp.spmatrix) -> SuperLU:
    """SuperLU factorisation of the sparse SPD matrix ``a`` (symmetric mode; ``.solve(b)`` solves)."""
    return splu(sp.csc_matrix(a), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True})


def cholmod_available() -> bool:
    """Whether CHOLMOD (through ``cvxopt``, an optional dependency) can be used."""
    try:
        import cvxopt.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True)
class LowerCSC:
    """The lower triangle (diagonal included) of a symmetric (n, n) matrix in compressed columns.

    Row indices increase within each column. ``pattern`` names the sparsity pattern for a
    :class:`SpdSolver`: matrices with the same id must have the same ``colptr`` and ``rowind``.
    """

    n: int
    colptr: np.ndarray
    rowind: np.ndarray
    values: np.ndarray
    pattern: int

    def matvec(self, x: np.ndarray) -> np.ndarray:
        """A x for the full symmetric A: L x + L' x - diag(A) x."""
        low, diag = self._lower()
        return low @ x + low.T @ x - diag * x

    def _lower(self) -> tuple[sp.csc_matrix, np.ndarray]:
        """The lower triangle as scipy CSC and the diagonal, built once per object."""
        held = self.__dict__.get("_low")
        if held is None:
            low = sp.csc_matrix((self.values, self.rowind, self.colptr), shape=(self.n, self.n))
            held = (low, low.diagonal())
            object.__setattr__(self, "_low", held)  # a cache, not part of the value
        return held

    def to_scipy(self) -> sp.csc_matrix:
        """The full symmetric matrix as scipy CSC."""
        low, _ = self._lower()
        return (low + sp.tril(low, -1).T).tocsc()


@dataclass
class SolveTiming:
    """Accumulated wall-clock seconds of :meth:`SpdSolver.solve`."""

    factor_s: float = 0.0
    solve_s: float = 0.0


@dataclass
class SpdSolver:
    """X = A^-1 B for SPD matrices given as :class:`LowerCSC`, reusing work across equal patterns.

    Args:
        backend: ``"cholmod"`` (``cvxopt.cholmod``, supernodal; ~5x faster than SuperLU on the
            metric of jaw_hyoid_tongue), ``"splu"`` (:func:`factor_spd`), or ``"auto"`` (CHOLMOD
            when cvxopt is installed).
        max_patterns: symbolic analyses kept (least recently used dropped).
    """

    backend: str = "auto"
    max_patterns: int = 8
    timing: SolveTiming = field(default_factory=SolveTiming)
    symbolic_reused: int = field(default=0, init=False)
    _cache: OrderedDict = field(default_factory=OrderedDict, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.backend not in FACTOR_BACKENDS:
            raise ValueError(f"factorisation backend must be one of {FACTOR_BACKENDS}, got {self.backend!r}")
        if self.backend == "auto":
            self.backend = "cholmod" if cholmod_available() else "splu"

    def solve(self, a: LowerCSC, rhs: np.ndarray) -> np.ndarray:
        """A^-1 rhs for ``rhs`` of shape (n,) or (n, k)."""
        return self.factorize(a).solve(rhs)

    def factorize(self, a: LowerCSC) -> SpdFactor:
        """The Cholesky (or LU) factor of A. With CHOLMOD the factor object is shared by every matrix
        of A's pattern: it stays valid until the next :meth:`factorize` of that pattern.

        Raises:
            NotPositiveDefinite: (CHOLMOD) A is not positive definite.
        """
        t0 = time.perf_counter()
        if self.backend == "cholmod":
            handle = self._cholmod(a)
        else:
            handle = factor_spd(a.to_scipy())
        self.timing.factor_s += time.perf_counter() - t0
        return SpdFactor(self, handle, a.n)

    def _cholmod(self, a: LowerCSC):
        import cvxopt
        import cvxopt.cholmod as chm

        held = self._cache.get(a.pattern)
        if held is not None and held[0].size == (a.n, a.n):
            A, F = held
            A.V = cvxopt.matrix(np.ascontiguousarray(a.values, float))
            self._cache.move_to_end(a.pattern)
            self.symbolic_reused += 1
        else:
            cols = np.repeat(np.arange(a.n, dtype=np.int64), np.diff(a.colptr))
            A = cvxopt.spmatrix(np.ascontiguousarray(a.values, float), np.ascontiguousarray(a.rowind, np.int64),
                                np.ascontiguousarray(cols), (a.n, a.n))
            colptr, rowind, _ = A.CCS
            if not (np.array_equal(np.array(colptr).ravel(), a.colptr) and
                    np.array_equal(np.array(rowind).ravel(), a.rowind)):
                raise ValueError("LowerCSC: row indices must increase within each column, without duplicates")
            F = chm.symbolic(A, uplo="L")
            self._cache[a.pattern] = (A, F)
            while len(self._cache) > self.max_patterns:
                self._cache.popitem(last=False)
        try:
            chm.numeric(A, F)
        except ArithmeticError as exc:  # CHOLMOD reports the column of the failing pivot
            raise NotPositiveDefinite(f"matrix not positive definite (pivot {exc})") from None
        return F


@dataclass
class SpdFactor:
    """A factorised SPD matrix from :meth:`SpdSolver.factorize`."""

    solver: SpdSolver
    handle: object
    n: int

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A^-1 rhs for ``rhs`` of shape (n,) or (n, k)."""
        rhs = np.asarray(rhs, float)
        t0 = time.perf_counter()
        if self.solver.backend == "cholmod":
            import cvxopt
            import cvxopt.cholmod as chm

            X = cvxopt.matrix(np.asfortranarray(rhs))
            chm.solve(self.handle, X)
            out = np.array(X)
            x = out.ravel() if rhs.ndim == 1 else out
        else:
            lu = self.handle
            # column by column: SuperLU's multi-column solve is ~3x slower than this loop here
            x = np.column_stack([lu.solve(np.ascontiguousarray(rhs[:, j])) for j in range(rhs.shape[1])]) \
                if rhs.ndim == 2 else lu.solve(rhs)
        self.solver.timing.solve_s += time.perf_counter() - t0
        return x
