"""The cached metric assembly and the pattern-reusing SPD solver against independent references.

References: :func:`converter.inverse.metric.effective_metric`, which sums the same metric terms with
plain scipy products (and is itself checked against the step's response to applied forces in
``test_analytic.py``), so these tests check the cached scatter and pattern bookkeeping; and dense
``numpy.linalg.solve`` for the solver.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from converter.inverse.metric import MetricAssembler, effective_metric
from converter.sparse import LowerCSC, SpdSolver, cholmod_available

BACKENDS = ["splu", pytest.param("cholmod", marks=pytest.mark.skipif(not cholmod_available(),
                                                                      reason="cvxopt not installed"))]


def _rel(a: LowerCSC, ref) -> float:
    return float(abs(a.to_scipy() - ref).max() / abs(ref).max())


def _check_sequence(m, d, ctrl_of_step, n_steps):
    """Assemble over a run; every matrix equals the reference and equal ids have equal patterns."""
    asm = MetricAssembler(m)
    seen: dict[int, tuple[bytes, bytes]] = {}
    for k in range(n_steps):
        d.ctrl[:] = ctrl_of_step(k)
        mujoco.mj_step(m, d)
        a = asm.assemble(d)
        assert _rel(a, effective_metric(m, d)) < 1e-14
        assert np.all(np.diff(a.colptr) >= 1) and a.colptr[-1] == len(a.rowind) == len(a.values)
        key = (a.colptr.tobytes(), a.rowind.tobytes())
        assert seen.setdefault(a.pattern, key) == key
    return asm, a


def test_assembler_equals_reference_on_the_flex(synth):
    m, controls, sites, d0 = synth
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, d0)
    asm, a = _check_sequence(m, d, lambda k: 0.3 + 0.2 * np.sin(0.3 * k + np.arange(4)), 12)
    assert d.nefmK > 0
    assert asm.hits >= 10  # the flex's pattern does not change: one scatter serves every step
    assert len(a.values) == (effective_metric(m, d).nnz + m.nv) // 2  # the lower triangle, once


def test_assembler_equals_reference_with_muscle_rows_and_limits(jaw):
    """jaw_hyoid: Peck passive springs and stiffness couple the jaw and the hyoid (entries outside
    M's block pattern, a pattern of their own) and the jaw's limit row is in its quadratic zone."""
    m, controls, sites, d0, a_open = jaw
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, d0)
    rng = np.random.default_rng(1)
    asm, a = _check_sequence(m, d, lambda k: controls.ctrl(np.clip(a_open + rng.uniform(0, 0.1, controls.n), 0, 1)), 8)
    assert d.nefmT + d.nefmA > 0 and d.nefc > 0
    assert len(a.values) > m.nC  # more entries than M's lower triangle: the couplings


@pytest.mark.parametrize("backend", BACKENDS)
def test_solver_matches_dense_and_reuses_analysis(synth, backend):
    m, controls, sites, d = synth
    asm, solver = MetricAssembler(m), SpdSolver(backend)
    a = asm.assemble(d)
    rhs = np.random.default_rng(0).standard_normal((m.nv, 3))
    dense = np.linalg.solve(a.to_scipy().toarray(), rhs)
    for _ in range(2):
        np.testing.assert_allclose(solver.solve(a, rhs), dense, rtol=1e-10, atol=1e-12 * np.abs(dense).max())
    np.testing.assert_allclose(solver.solve(a, rhs[:, 0]), dense[:, 0], rtol=1e-10, atol=1e-12 * np.abs(dense).max())
    if backend == "cholmod":
        assert solver.symbolic_reused == 2
        # the same pattern id with other values: the kept analysis, the new values
        b = LowerCSC(a.n, a.colptr, a.rowind, 2.0 * a.values, a.pattern)
        np.testing.assert_allclose(solver.solve(b, rhs), dense / 2, rtol=1e-10, atol=1e-12 * np.abs(dense).max())


@pytest.mark.skipif(not cholmod_available(), reason="cvxopt not installed")
def test_solver_rejects_unsorted_rows():
    # 2x2 lower triangle with the rows of column 0 given out of order
    bad = LowerCSC(2, np.array([0, 2, 3]), np.array([1, 0, 1]), np.array([1.0, 4.0, 3.0]), pattern=0)
    with pytest.raises(ValueError, match="increase"):
        SpdSolver("cholmod").solve(bad, np.ones(2))
