import numpy as np
from scipy.spatial.transform import Rotation

from converter.registration.proximity import TriangleMeshIndex
from converter.registration.rigid import Similarity, fit_similarity, icp


def test_fit_similarity_exact():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(50, 3))
    tf = Similarity(Rotation.from_rotvec([0.3, 0.2, -1.0]).as_matrix(), np.array([1.0, 2.0, 3.0]), 0.7)
    est = fit_similarity(src, tf.apply(src))
    np.testing.assert_allclose(est.rotation, tf.rotation, atol=1e-12)
    assert abs(est.scale - 0.7) < 1e-12


def test_icp_recovers_rigid_transform_of_jaw(artisynth):
    import trimesh

    from converter.data import fetch

    m = trimesh.load(fetch("jawTongue/geometry/ubcjaw_symmetric.obj"), process=False, force="mesh")
    v = np.asarray(m.vertices)
    target = TriangleMeshIndex(v, np.asarray(m.faces))
    truth = Similarity(Rotation.from_rotvec([0.04, -0.03, 0.05]).as_matrix(), np.array([0.002, -0.001, 0.0015]))
    moved = truth.inverse().apply(v)  # source points; ICP must find `truth`
    res = icp(moved, target, max_iterations=300, tol=1e-14)
    np.testing.assert_allclose(res.transform.rotation, truth.rotation, atol=1e-6)
    np.testing.assert_allclose(res.transform.translation, truth.translation, atol=1e-6)
    assert res.rms < 1e-6


def test_similarity_inverse_and_compose():
    rng = np.random.default_rng(2)
    tf = Similarity(Rotation.from_rotvec([0.3, -0.5, 0.9]).as_matrix(), np.array([0.1, 0.2, -0.3]), 1.3)
    x = rng.normal(size=(10, 3))
    np.testing.assert_allclose(tf.inverse().apply(tf.apply(x)), x, atol=1e-12)
    np.testing.assert_allclose(tf.compose(tf.inverse()).apply(x), x, atol=1e-12)
