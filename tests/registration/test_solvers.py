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
