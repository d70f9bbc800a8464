import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from converter.registration.asap import TriangleAsap, VolumeAsap
from converter.registration.shapes import box_surface, hex_block, hex_to_tets, orient_tets

R = Rotation.from_rotvec([0.7, -1.2, 0.4]).as_matrix()
S = 1.7
T = np.array([0.1, -0.2, 0.05])


def _similar(x):
    return S * x @ R.T + T


@pytest.mark.parametrize("kind", ["hex", "tet"])
def test_volumetric_similarity_zero_energy_and_recovery(kind):
    nodes, hexes = hex_block((0.02, 0.03, 0.01), (3, 4, 2))
    cells = {"hex": hexes} if kind == "hex" else {"tet": orient_tets(nodes, hex_to_tets(hexes))}
    model = VolumeAsap(nodes, cells)
    x = _similar(nodes)
    for _ in range(5):  # eq. 3.10 is incremental
        model.local_step(x)
    g = model.groups[0]
    assert model.energy(x) < 1e-20
    np.testing.assert_allclose(g.rotations, np.broadcast_to(R, g.rotations.shape), atol=1e-10)
    np.testing.assert_allclose(g.scales, S, rtol=1e-10)


def test_triangle_similarity_zero_energy_and_recovery():
    v, f = box_surface((0.02, 0.03, 0.01), (4, 5, 3))
    model = TriangleAsap(v, f)
    x = _similar(v)
    model.local_step(x)
    assert model.energy(x) < 1e-20
    np.testing.assert_allclose(model.rotations, np.broadcast_to(R, model.rotations.shape), atol=1e-10)
    np.testing.assert_allclose(model.scales, S, rtol=1e-10)


def _small_model(which: str):
    """A box surface (one-ring units) or a hex block (element units), and its rest nodes."""
    if which == "tri":
        v, f = box_surface((0.02, 0.03, 0.01), (3, 3, 2))
        return TriangleAsap(v, f), v
    v, hexes = hex_block((0.02, 0.03, 0.01), (2, 3, 2))
    return VolumeAsap(v, {"hex": hexes}), v


@pytest.mark.parametrize("which", ["tri", "vol"])
def test_quadratic_form_matches_energy(which):
    rng = np.random.default_rng(1)
    model, v = _small_model(which)
    y = _similar(v) + 1e-3 * rng.normal(size=v.shape)
    model.local_step(y)
    h, b = model.hessian_matrix(), model.rhs().ravel()
    z = y + 1e-3 * rng.normal(size=v.shape)
    quad = lambda p: p.ravel() @ (h @ p.ravel()) - 2 * b @ p.ravel()  # noqa: E731
    assert np.isclose(model.energy(z) - model.energy(y), quad(z) - quad(y), rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(model.hessian_apply(z).ravel(), h @ z.ravel(), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("which", ["tri", "vol"])
def test_scalar_hessian_is_the_xyz_average_of_the_hessian(which):
    rng = np.random.default_rng(2)
    model, v = _small_model(which)
    if which == "vol":
        model.set_multipliers(rng.uniform(0.2, 1.0, size=model.n_elements))
    model.local_step(_similar(v) + 1e-3 * rng.normal(size=v.shape))
    h = model.hessian_matrix().tocsr()
    average = (h[0::3, 0::3] + h[1::3, 1::3] + h[2::3, 2::3]) / 3.0
    np.testing.assert_allclose(model.scalar_hessian().toarray(), average.toarray(), rtol=1e-12, atol=1e-12 * abs(h).max())


def test_volume_hessian_is_reassembled_after_each_local_step():
    rng = np.random.default_rng(4)
    v, hexes = hex_block((0.02, 0.03, 0.01), (2, 2, 2))
    model = VolumeAsap(v, {"hex": hexes})
    model.local_step(_similar(v))
    h1 = model.hessian_matrix().toarray()
    model.local_step(_similar(v) + 2e-3 * rng.normal(size=v.shape))
    h2 = model.hessian_matrix().toarray()
    assert not np.allclose(h1, h2)
    model.set_multipliers(np.full(model.n_elements, 0.5))
    np.testing.assert_allclose(model.hessian_matrix().toarray(), 0.5 * h2, rtol=1e-12, atol=1e-14 * abs(h2).max())


def test_flat_rest_element_has_no_unit_and_changes_nothing():
    """A near-zero-volume rest tet (the frank soft palate has one of 1e-21 m^3) would divide by a zero
    best-fit scale; it is left out of the energy."""
    nodes, hexes = hex_block((0.02, 0.03, 0.01), (2, 2, 1))
    tets = orient_tets(nodes, hex_to_tets(hexes))
    a, b, c = nodes[tets[0, :3]]
    n = np.cross(b - a, c - a)
    apex = (a + b + c) / 3 + 1e-14 * n / np.linalg.norm(n)  # 1e-14 m above the face: volume ~1e-19 m^3
    nodes = np.vstack([nodes, apex])
    flat = orient_tets(nodes, np.array([[tets[0, 0], tets[0, 1], tets[0, 2], len(nodes) - 1]]))
    plain, with_flat = VolumeAsap(nodes, {"tet": tets}), VolumeAsap(nodes, {"tet": np.vstack([tets, flat])})
    assert with_flat.n_elements == plain.n_elements
    rng = np.random.default_rng(3)
    x = _similar(nodes) + 1e-4 * rng.standard_normal(nodes.shape)
    for model in (plain, with_flat):
        model.local_step(x)
    e = with_flat.energy(x)
    assert np.isfinite(e) and e == pytest.approx(plain.energy(x), rel=1e-12)
    assert np.isfinite(with_flat.hessian_matrix().data).all()
