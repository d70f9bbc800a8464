"""Step 1, correspondence establishment (thesis §3.1.1, eq. 3.1).

The surface of a reference component is registered to its target by minimising

    E_CE = E_corr + w_ASAP E_ASAP                                          (3.1)

with bidirectional closest-point pairs recomputed every iteration (:mod:`correspondence`) and the
triangle ASAP energy (:class:`asap.TriangleAsap`). Each iteration: pairs, ASAP local step, one
sparse global solve (to a relative residual of 1e-10 by conjugate gradients preconditioned with the
factorisation of a recent iteration's matrix, :class:`SpdSequenceSolver`). Schedule: ``w_ASAP``
starts at 1.0; whenever the relative change of E_corr between consecutive iterations is below 0.1
it is reduced by 0.01; the step ends when it would drop below 0.02 (or after ``max_iterations``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from converter.registration.asap import TriangleAsap
from converter.registration.correspondence import (
    CorrespondenceConfig,
    Pairs,
    forward_pairs,
    landmark_pairs,
    reverse_pairs,
    sample_target,
)
from converter.registration.elements import FloatArray, IntArray
from converter.registration.meshes import Landmarks, TriangleSurface
from converter.registration.pcg import pcg
from converter.registration.proximity import TriangleMeshIndex
from converter.registration.timing import ProgressFn, Timings, no_progress
from converter.sparse import factor_spd


@dataclass(frozen=True)
class EstablishmentConfig:
    """Weight schedule of eq. 3.1 and the correspondence settings.

    ``project_targets``: the fixed targets ``t_c`` of eq. 3.5 are the points of the target surface
    closest to the established positions (true), or the established positions themselves (false).
    The established surface still carries the ASAP regularisation of the last weight (0.02), so it
    lies ~0.5 mm off a real target; projecting makes ``t_c`` points of ``T`` as eq. 3.5 intends.
    """

    w_start: float = 1.0
    w_step: float = 0.01
    w_min: float = 0.02
    rel_change: float = 0.1
    max_iterations: int = 400
    project_targets: bool = True
    correspondence: CorrespondenceConfig = field(default_factory=CorrespondenceConfig)


@dataclass
class EstablishmentResult:
    """Registered surface ``positions`` (V, 3) m (same vertex order as the input surface), the
    per-iteration ``history`` (dicts: iteration, w_asap, e_corr, e_asap, pairs) and timings."""

    positions: FloatArray
    history: list[dict[str, float]]
    timings: Timings


def _factorise_spd(a: sp.csc_matrix) -> Callable[[FloatArray], FloatArray]:
    shift = 1e-12 * float(np.abs(a.diagonal()).mean() or 1.0)
    return factor_spd(a + shift * sp.identity(a.shape[0], format="csc")).solve


def solve_spd(a: sp.spmatrix, b: FloatArray) -> FloatArray:
    """Solve ``a x = b`` for a sparse SPD ``a`` (SuperLU; a tiny diagonal shift guards singularity)."""
    return _factorise_spd(sp.csc_matrix(a))(b)


class SpdSequenceSolver:
    """Solves a sequence of slowly changing sparse SPD systems (one per establishment iteration).

    Each system is solved by conjugate gradients preconditioned with the factorisation of an
    earlier matrix of the sequence, to a relative residual ``rtol``; when that takes more than
    ``max_iterations`` steps the current matrix is assembled and factorised (and solved directly)
    instead. With the factorisation at most a few iterations old this takes 4-6 steps of
    matrix-free products and triangular solves, instead of an assembly and a factorisation.
    """

    def __init__(self, rtol: float = 1e-10, max_iterations: int = 8) -> None:
        self.rtol = rtol
        self.max_iterations = max_iterations
        self.factorisations = 0
        self._solve: Callable[[FloatArray], FloatArray] | None = None

    def solve(
        self, apply_a: Callable[[FloatArray], FloatArray], matrix: Callable[[], sp.spmatrix], b: FloatArray, x0: FloatArray
    ) -> FloatArray:
        """``x`` with ``A x = b``: ``apply_a`` is the product with A (flat vectors), ``matrix()`` A itself."""
        if self._solve is not None:
            res = pcg(apply_a, b, x0, self._solve, self.max_iterations, rtol=self.rtol)
            if res.converged:
                return res.x
        self._solve = _factorise_spd(sp.csc_matrix(matrix()))
        self.factorisations += 1
        return self._solve(b)


def _system(pairs: Pairs, asap: TriangleAsap, w: float) -> tuple[Callable[[FloatArray], FloatArray], Callable[[], sp.spmatrix]]:
    """The Hessian of ``E_corr + w E_ASAP``: a matrix-free product (flat vectors) and the matrix."""
    lap = asap.laplacian()

    def apply(v: FloatArray) -> FloatArray:
        vm = v.reshape(-1, 3)
        return (pairs.hessian_apply(vm) + w * (lap @ vm)).ravel()

    def matrix() -> sp.spmatrix:
        return pairs.hessian() + w * sp.kron(lap, sp.identity(3), format="csr")

    return apply, matrix


def establish(
    vertices: FloatArray,
    faces: IntArray,
    target: TriangleSurface,
    length_scale: float,
    config: EstablishmentConfig | None = None,
    landmarks: Landmarks | None = None,
    name: str = "rc",
    progress: ProgressFn = no_progress,
) -> EstablishmentResult:
    """Register the surface (``vertices`` (V, 3) m, ``faces``) to ``target`` (eq. 3.1 schedule).

    ``landmarks.indices`` index ``vertices``. ``length_scale`` (m) normalises E_corr.
    """
    cfg = config or EstablishmentConfig()
    ccfg = cfg.correspondence
    timings = Timings()
    with timings.measure("establish.setup", -1, name):
        tindex = TriangleMeshIndex(target.vertices, target.faces)
        samples, sample_normals = sample_target(tindex, ccfg.reverse_samples, ccfg.seed)
        asap = TriangleAsap(vertices, faces)
        source = TriangleMeshIndex(vertices, faces, k=2)
        solver = SpdSequenceSolver()
    x = np.array(vertices, dtype=float)
    n = len(x)
    w = cfg.w_start
    prev: float | None = None
    history: list[dict[str, float]] = []
    total = int(round((cfg.w_start - cfg.w_min) / cfg.w_step)) + 1
    for it in range(cfg.max_iterations):
        with timings.measure("establish.correspondences", -1, name):
            parts = [forward_pairs(x, faces, tindex, ccfg, length_scale), reverse_pairs(x, faces, samples, sample_normals, ccfg, length_scale, source)]
            if landmarks is not None and len(landmarks.indices):
                per = float(parts[0].weights[0]) if parts[0].count else 1.0 / length_scale**2
                parts.append(landmark_pairs(landmarks, n, per))
            pairs = Pairs.concat(parts)
            e_corr = pairs.energy(x)
        with timings.measure("establish.local", -1, name):
            asap.local_step(x)
            e_asap = asap.energy(x)
        history.append({"iteration": it, "w_asap": w, "e_corr": e_corr, "e_asap": e_asap, "pairs": pairs.count})
        if prev is not None and abs(prev - e_corr) / max(prev, 1e-300) < cfg.rel_change:
            w -= cfg.w_step
            if w < cfg.w_min - 1e-12:
                break
        prev = e_corr
        with timings.measure("establish.global", -1, name):
            b = pairs.rhs() + w * asap.rhs()
            apply, matrix = _system(pairs, asap, w)
            x = solver.solve(apply, matrix, b.ravel(), x.ravel()).reshape(n, 3)
        progress(f"establish {name}", min(int(round((cfg.w_start - w) / cfg.w_step)) + 1, total), total)
    return EstablishmentResult(x, history, timings)
