import numpy as np
import pytest

from converter.registration.lattice import (
    TRILINEAR_SAFE_RATIO,
    clamp_ball,
    fit_lattice,
    injective_radius,
    random_bounded_displacements,
)


@pytest.mark.parametrize("degree", [1, 3])
def test_identity_and_smoothness(degree):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(300, 3)) * [0.03, 0.02, 0.01]
    lat = fit_lattice(pts, 0.01, degree)
    np.testing.assert_allclose(lat.basis(pts) @ lat.control_points, pts, atol=1e-14)
    a = rng.normal(size=(3, 3)) * 0.1
    d = lat.control_points @ a.T
    assert np.isclose(np.einsum("ci,ci->", d, lat.smoothness() @ d), np.sum(a**2) * lat.volume)


def test_injectivity_bound_random_lattice():
    rng = np.random.default_rng(42)
    lat = fit_lattice(rng.normal(size=(200, 3)) * [0.03, 0.02, 0.015], 0.012, 1)
    for _ in range(3):
        d = random_bounded_displacements(lat, TRILINEAR_SAFE_RATIO, rng)
        # push every point to the bound: the hardest case for the guarantee
        d *= injective_radius(lat) / np.linalg.norm(d, axis=1, keepdims=True)
        dets = lat.jacobian_dets(lat.control_points + d, samples=3)
        assert dets.min() > 0


def test_thesis_one_third_bound_is_not_sufficient_for_trilinear():
    lat = fit_lattice(np.array([[0, 0, 0], [1, 1, 1.0]]), 1.0, 1, margin=0.0, axes=np.eye(3))
    ctrl = lat.control_points.copy()
    m = 1.0 / 3.0 - 1e-3  # within the thesis bound of 1/3 spacing
    diag = np.ones(3) / np.sqrt(3)
    u = lat.to_lattice(ctrl)
    corner0 = np.all(u < 0.5, axis=1)
    corner_adj = np.isclose(u.sum(axis=1), u.min(axis=1) * 0 + 1) & (u.max(axis=1) > 0.5) & (np.sort(u, axis=1)[:, 1] < 0.5)
    d = np.zeros_like(ctrl)
    d[corner0] = m * diag
    d[corner_adj] = -m * diag
    assert np.linalg.norm(d, axis=1).max() < 1.0 / 3.0
    assert lat.jacobian_dets(ctrl + d, samples=3).min() < 0
    d_safe, _ = clamp_ball(d, injective_radius(lat))
    assert lat.jacobian_dets(ctrl + d_safe, samples=3).min() > 0


@pytest.mark.parametrize("degree", [1, 3])
def test_jacobian_dets_match_the_basis_derivatives(degree):
    rng = np.random.default_rng(3)
    lat = fit_lattice(rng.normal(size=(100, 3)) * [0.03, 0.02, 0.015], 0.01, degree)
    ctrl = lat.control_points + random_bounded_displacements(lat, 0.25, rng)
    cells = np.array([0, 7, int(np.prod(lat.cells)) - 1])
    dets = lat.jacobian_dets(ctrl, samples=3, cells=cells)
    s = np.clip(np.linspace(0.0, 1.0, 3), 1e-9, 1 - 1e-9)
    grid = np.stack([g.ravel() for g in np.meshgrid(s, s, s, indexing="ij")], axis=1)
    ijk = np.stack(np.unravel_index(cells, tuple(int(c) for c in lat.cells)), axis=1)
    x = lat.from_lattice((ijk[:, None, :] + grid[None]).reshape(-1, 3))
    cols = [lat.basis(x, derivative=k) @ ctrl / lat.spacing[k] for k in range(3)]
    ref = np.linalg.det(np.stack(cols, axis=-1) @ lat.axes.T).reshape(len(cells), -1)
    assert dets.shape == (3, 27)
    np.testing.assert_allclose(dets, ref, rtol=1e-10, atol=1e-12)
