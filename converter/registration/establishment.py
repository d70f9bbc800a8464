"""Step 1, correspondence establishment (thesis §3.1.1, eq. 3.1).

The surface of a reference component is registered to its target by minimising

    E_CE = E_corr + w_ASAP E_ASAP                                          (3.1)

with bidirectional closest-point pairs recomputed every iteration (:mod:`correspondence`) and the
triangle ASAP energy (:class:`asap.TriangleAsap`). Each iteration: pairs, ASAP local step, one
sparse global solve. Schedule: ``w_ASAP`` starts at 1.0; whenever the relative change of E_corr
between consecutive iterations is below 0.1 it is reduced by 0.01; the step ends when it would drop
below 0.02 (or after ``max_iterations``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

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
from converter.registration.proximity import TriangleMeshIndex
from converter.registration.timing import ProgressFn, Timings, no_progress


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


def solve_spd(a: sp.spmatrix, b: FloatArray) -> FloatArray:
    """Solve ``a x = b`` for a sparse SPD ``a`` (SuperLU; a tiny diagonal shift guards singularity)."""
    a = sp.csc_matrix(a)
    shift = 1e-12 * float(np.abs(a.diagonal()).mean() or 1.0)
    lu = splu(a + shift * sp.identity(a.shape[0], format="csc"))
    return lu.solve(b)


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
    x = np.array(vertices, dtype=float)
    n = len(x)
    w = cfg.w_start
    prev: float | None = None
    history: list[dict[str, float]] = []
    total = int(round((cfg.w_start - cfg.w_min) / cfg.w_step)) + 1
    for it in range(cfg.max_iterations):
        with timings.measure("establish.correspondences", -1, name):
            parts = [forward_pairs(x, faces, tindex, ccfg, length_scale), reverse_pairs(x, faces, samples, sample_normals, ccfg, length_scale)]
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
            a = pairs.hessian() + w * asap.hessian_matrix()
            b = pairs.rhs() + w * asap.rhs()
            x = solve_spd(a, b.ravel()).reshape(n, 3)
        progress(f"establish {name}", min(int(round((cfg.w_start - w) / cfg.w_step)) + 1, total), total)
    return EstablishmentResult(x, history, timings)
