import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from converter.registration.meshes import Component, TriangleSurface
from converter.registration.pipeline import establish_pairs
from converter.registration.establishment import EstablishmentConfig
from converter.registration.proximity import TriangleMeshIndex
from converter.registration.rigid import Similarity, proper_axis_maps, align_principal_axes
from converter.registration.shapes import box_surface, sphere_surface


def test_closest_points_match_brute_force():
    v, f = sphere_surface(1.0, (0, 0, 0), 2)
    v = v * [1.0, 0.6, 0.3]
    q = np.random.default_rng(0).normal(size=(300, 3))
    cp = TriangleMeshIndex(v, f, k=8).query(q)
    pt, d, _ = trimesh.proximity.closest_point(trimesh.Trimesh(v, f, process=False), q)
    np.testing.assert_allclose(cp.distance, d, atol=1e-12)
    np.testing.assert_allclose(cp.point, pt, atol=1e-12)
    np.testing.assert_allclose(np.einsum("qk,qki->qi", cp.bary, v[f[cp.face]]), cp.point, atol=1e-12)


def _asymmetric_surface():
    v, f = box_surface((0.04, 0.025, 0.012), (8, 5, 3), (-0.02, -0.0125, -0.006))
    v = v.copy()
    v[:, 2] += 0.004 * (v[:, 0] / 0.02) ** 2 + 0.002 * (v[:, 1] > 0)  # no mirror symmetry left
    return v, f


def test_pca_sign_search_recovers_a_similarity():
    v, f = _asymmetric_surface()
    truth = Similarity(Rotation.from_rotvec([0.4, -2.5, 1.1]).as_matrix(), np.array([0.1, -0.05, 0.02]), 1.3)
    target = TriangleMeshIndex(truth.apply(v), f)
    res = align_principal_axes(v, f, target)
    assert res.rms < 1e-6
    np.testing.assert_allclose(res.transform.apply(v), truth.apply(v), atol=1e-6)


def test_axis_maps_counts():
    assert len(proper_axis_maps()) == 24
    assert len(proper_axis_maps(np.array([[3.0, 2.0, 1.0], [3.0, 2.0, 1.0]]))) == 4
    assert len(proper_axis_maps(np.array([[3.0, 2.0, 1.9], [3.0, 2.0, 1.0]]))) == 8


def test_established_targets_lie_on_the_target():
    vb, fb = box_surface((0.02, 0.02, 0.02), (4, 4, 4), (-0.01, -0.01, -0.01))
    vs, fs = sphere_surface(0.012, (0.0, 0.0, 0.0), 2)
    comp = Component("box", vb, triangles=fb, target=TriangleSurface(vs, fs))
    est = establish_pairs([comp], EstablishmentConfig(w_start=0.1, w_step=0.04))
    d = TriangleMeshIndex(vs, fs).query(est.pairs["box"].targets).distance
    assert d.max() < 1e-12


def test_moved_index_matches_a_fresh_one_and_open_boundaries():
    v, f = sphere_surface(1.0, (0, 0, 0), 2)
    keep = v[f].mean(axis=1)[:, 2] > -0.3  # an open cap: it has a boundary
    f = f[keep]
    rng = np.random.default_rng(5)
    q = rng.normal(size=(200, 3))
    base = TriangleMeshIndex(v, f, k=3)
    w = v * [1.2, 0.9, 1.0] + 0.01 * rng.normal(size=v.shape)
    a, b = base.moved(w).query(q), TriangleMeshIndex(w, f, k=3).query(q)
    for field in ("point", "face", "bary", "distance", "normal", "on_boundary"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    edges = {}
    for tri in f:
        for i, j in ((0, 1), (1, 2), (2, 0)):
            e = (min(tri[i], tri[j]), max(tri[i], tri[j]))
            edges[e] = edges.get(e, 0) + 1
    expected = np.zeros(len(v), dtype=bool)
    for (i, j), n in edges.items():
        if n == 1:
            expected[[i, j]] = True
    np.testing.assert_array_equal(base.boundary, expected)
    assert expected.any() and a.on_boundary.any()
