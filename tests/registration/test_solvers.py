import numpy as np
import scipy.sparse as sp

from converter.registration.establishment import SpdSequenceSolver, solve_spd
from converter.registration.metrics import eta_stats, volume_quality
from converter.registration.shapes import hex_block


def _spd(diagonal: np.ndarray) -> sp.csr_matrix:
    n = len(diagonal)
    lap = sp.diags([-np.ones(n - 1), 2.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    return sp.csr_matrix(lap + sp.diags(diagonal))


def test_sequence_solver_matches_direct_solves_and_refactorises_when_needed():
    rng = np.random.default_rng(0)
    solver = SpdSequenceSolver(rtol=1e-12, max_iterations=6)
    x = np.zeros(200)
    base = rng.uniform(0.5, 0.6, 200)
    for k in range(8):
        # slowly changing, then (k >= 6) far from the factorised matrix
        a = _spd(base * (1 + 1e-3 * k) if k < 6 else 0.01 * base * (k - 4))
        b = rng.normal(size=200)
        x = solver.solve(lambda v, a=a: a @ v, lambda a=a: a, b, x)
        np.testing.assert_allclose(x, solve_spd(a, b), rtol=1e-9, atol=1e-9 * np.abs(x).max())
    assert 2 <= solver.factorisations < 8


def test_eta_stats_match_the_quality_report():
    nodes, hexes = hex_block((0.02, 0.02, 0.01), (3, 3, 2))
    x = nodes.copy()
    x[hexes[0, 6]] = x[hexes[0, 0]] - 0.001  # fold one element
    q, s = volume_quality(x, {"hex": hexes}), eta_stats(x, {"hex": hexes})
    assert s.inverted == q.inverted >= 1
    assert np.isclose(s.eta_min, q.eta_min) and np.isclose(s.eta_mean, q.eta_mean)


def test_pcg_solves_spd_systems_and_respects_the_free_mask():
    from converter.registration.pcg import pcg

    rng = np.random.default_rng(0)
    q = rng.standard_normal((30, 30))
    a = q @ q.T + 30 * np.eye(30)
    b = rng.standard_normal(30)
    jacobi = 1.0 / np.diag(a)
    res = pcg(lambda v: a @ v, b, np.zeros(30), lambda r: jacobi * r, 100, rtol=1e-12)
    assert res.converged and res.iterations <= 30
    np.testing.assert_allclose(res.x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
    short = pcg(lambda v: a @ v, b, np.zeros(30), lambda r: jacobi * r, 2, rtol=1e-12)
    assert not short.converged and short.iterations == 2
    free = np.arange(30) >= 10  # the first ten stay at x0; the rest solve A_ff x_f = b_f - A_fc x0_c
    x0 = rng.standard_normal(30)
    masked = pcg(lambda v: a @ v, b, x0, lambda r: jacobi * r, 100, rtol=1e-12, free=free)
    np.testing.assert_array_equal(masked.x[~free], x0[~free])
    expect = np.linalg.solve(a[np.ix_(free, free)], b[free] - a[np.ix_(free, ~free)] @ x0[~free])
    np.testing.assert_allclose(masked.x[free], expect, rtol=1e-9, atol=1e-12)
