import numpy as np
import pytest

from converter.quality import element_quality, mesh_quality
from converter.registration.elements import IDEAL_ELEMENTS, boundary_faces
from converter.registration.metrics import triangle_mean_ratio
from converter.registration.quality_control import QualityControl, QualityControlConfig


def element_eta_jr(x, kind):
    """(eta, jr, volume) of elements x (E, n, 3) through converter.quality."""
    e, n, _ = x.shape
    q = element_quality(x.reshape(-1, 3), np.arange(e * n).reshape(e, n), kind)
    return q.eta, q.jr, q.volume


@pytest.mark.parametrize("kind", ["tet", "wedge", "hex", "pyramid"])
def test_ideal_and_degenerate_elements(kind):
    x = IDEAL_ELEMENTS[kind]
    eta, jr, vol = element_eta_jr(x[None] * 3.0, kind)
    assert np.isclose(eta[0], 1.0) and np.isclose(jr[0], 1.0) and vol[0] > 0
    flat = x.copy()
    flat[:, 2] = 0.0
    eta, jr, _ = element_eta_jr(flat[None], kind)
    assert eta[0] == 0.0 and jr[0] <= 0


def test_analytic_values():
    # a unit cube stretched by 2 in x: corner matrix diag(2,1,1) -> 3*2^(2/3)/6
    x = IDEAL_ELEMENTS["hex"] * np.array([2.0, 1.0, 1.0])
    assert np.isclose(element_eta_jr(x[None], "hex")[0][0], 3 * 2 ** (2 / 3) / 6)
    # right-angled unit tet: 12 (3V)^(2/3) / sum l^2 = 12 * 0.5^(2/3) / 9
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    assert np.isclose(element_eta_jr(tet[None], "tet")[0][0], 12 * 0.5 ** (2 / 3) / 9)
    tri = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    assert np.isclose(triangle_mean_ratio(tri, np.array([[0, 1, 2]]))[0], 1.0)


def test_mesh_quality_report_and_boundary():
    x = IDEAL_ELEMENTS["hex"]
    rep = mesh_quality(x, {"hex": np.arange(8)[None]})
    assert rep.n_inverted == 0 and np.isclose(rep.volume, 1.0)
    assert len(boundary_faces({"hex": np.arange(8)[None]})) == 12


def test_quality_control_zero_for_ideal_and_improves_poor_element():
    qc = QualityControl({"hex": np.arange(8)[None]}, QualityControlConfig(), n_nodes=8)
    ideal = IDEAL_ELEMENTS["hex"] * 0.01
    qc.local_step(ideal)
    assert qc.energy(ideal) < 1e-24
    rng = np.random.default_rng(3)
    poor = ideal * np.array([3.0, 1.0, 0.3]) + rng.normal(scale=0.002, size=(8, 3))
    eta0 = element_eta_jr(poor[None], "hex")[0][0]
    x = poor.copy()
    for _ in range(5):  # local/global minimisation of E_quality alone
        qc.local_step(x)
        x = qc.rhs() / qc.diagonal()[:, None]
    assert element_eta_jr(x[None], "hex")[0][0] > max(eta0, 0.99)
    qc.local_step(poor)
    w, alpha = qc.gaussian_factors(np.array([0.05, 0.9]))
    assert w[0] > w[1] and alpha[0] > alpha[1]
