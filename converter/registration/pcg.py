"""Preconditioned conjugate gradients for the registration's SPD systems (flat vectors).

Both users solve small SPD systems many times with a good preconditioner at hand (a factorisation
of a recent matrix, or a Jacobi diagonal), so a few iterations suffice. The inner products avoid
BLAS: on a loaded 2-core machine a threaded BLAS level-1 call on a 12k-vector took ~8 ms instead of
~5 us.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from converter.registration.elements import FloatArray


@dataclass(frozen=True)
class PcgResult:
    """The last iterate, whether ``|r| <= rtol |b|`` was reached, and the iterations taken."""

    x: FloatArray
    converged: bool
    iterations: int


def dot(a: FloatArray, b: FloatArray) -> float:
    """Inner product of flat vectors without BLAS."""
    return float(np.einsum("i,i->", a, b))


def pcg(
    apply_a: Callable[[FloatArray], FloatArray],
    b: FloatArray,
    x0: FloatArray,
    precond: Callable[[FloatArray], FloatArray],
    iterations: int,
    *,
    rtol: float = 1e-8,
    free: np.ndarray | None = None,
) -> PcgResult:
    """At most ``iterations`` PCG updates for SPD ``A x = b`` from ``x0``.

    Stops early once ``|r| <= rtol |b|`` (converged) or on a breakdown (``r.z <= 0`` or
    ``d.A d <= 0``: not converged). With ``free`` (a boolean mask), DOFs outside it stay at ``x0``.
    """

    def masked(v: FloatArray) -> FloatArray:
        return v if free is None else np.where(free, v, 0.0)

    x = x0.copy()
    r = masked(b - apply_a(x))
    bm = masked(b)
    tol = rtol * max(np.sqrt(dot(bm, bm)), 1e-300)
    z = masked(precond(r))
    d = z.copy()
    rz = dot(r, z)
    for k in range(iterations):
        if np.sqrt(dot(r, r)) <= tol:
            return PcgResult(x, True, k)
        ad = masked(apply_a(d))
        dad = dot(d, ad)
        if dad <= 0 or rz <= 0:
            return PcgResult(x, False, k)
        alpha = rz / dad
        x += alpha * d
        r -= alpha * ad
        z = masked(precond(r))
        rz_new = dot(r, z)
        d = z + (rz_new / rz) * d
        rz = rz_new
    return PcgResult(x, bool(np.sqrt(dot(r, r)) <= tol), iterations)
