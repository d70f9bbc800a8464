"""Finite-element building blocks for the volumetric element types used by the registration.

Conventions (shared with :mod:`converter.quality`): ``cells`` is a dict keyed by element type
``"tet"`` (4 nodes), ``"pyramid"`` (5), ``"wedge"`` (6), ``"hex"`` (8) of 0-based node indices.
Node orders are ANSYS/VTK: hex ``I J K L`` bottom quad (counter-clockwise seen from the top),
``M N O P`` above; wedge ``I J K`` bottom triangle, ``M N O`` above; pyramid base quad then apex;
a tet is positive when ``det[b-a, c-a, d-a] > 0``.

The module gives, per type, the corner table (each node with its three edge neighbours in
right-handed order, as Verdict uses them), the ideal element (edge length 1), isoparametric
shape-function derivatives with a Gauss rule, and the linear-elastic stiffness
``K_e = int B^T D B dV`` (thesis eq. 3.15) with unit Young's modulus.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from converter.errors import InputError
from converter.quality import DEGENERATE_VOLUME, degenerate  # noqa: F401  (the one rule, re-exported here)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

ELEMENT_ORDER: tuple[str, ...] = ("tet", "pyramid", "wedge", "hex")
"""Order in which per-element arrays of several types are concatenated."""

NODES_PER_ELEMENT: dict[str, int] = {"tet": 4, "pyramid": 5, "wedge": 6, "hex": 8}

CORNERS: dict[str, IntArray] = {
    "tet": np.array([[0, 1, 2, 3]]),
    "pyramid": np.array([[0, 1, 3, 4], [1, 2, 0, 4], [2, 3, 1, 4], [3, 0, 2, 4]]),
    "wedge": np.array([[0, 1, 2, 3], [1, 2, 0, 4], [2, 0, 1, 5], [3, 5, 4, 0], [4, 3, 5, 1], [5, 4, 3, 2]]),
    "hex": np.array(
        [
            [0, 1, 3, 4], [1, 2, 0, 5], [2, 3, 1, 6], [3, 0, 2, 7],
            [4, 7, 5, 0], [5, 4, 6, 1], [6, 5, 7, 2], [7, 6, 4, 3],
        ]
    ),
}
"""Rows ``[node, e1, e2, e3]``: the corner matrix is ``[x_e1 - x_node, x_e2 - x_node, x_e3 - x_node]``."""

_S3 = np.sqrt(3.0)
IDEAL_ELEMENTS: dict[str, FloatArray] = {
    "tet": np.array([[0, 0, 0], [1, 0, 0], [0.5, _S3 / 2, 0], [0.5, _S3 / 6, np.sqrt(2.0 / 3.0)]]),
    "pyramid": np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1 / np.sqrt(2.0)]]),
    "wedge": np.array([[0, 0, 0], [1, 0, 0], [0.5, _S3 / 2, 0], [0, 0, 1], [1, 0, 1], [0.5, _S3 / 2, 1]]),
    "hex": np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float
    ),
}
"""Ideal (mean ratio 1) elements with unit edges, in the node order above."""


def corner_matrices(x: FloatArray, kind: str) -> FloatArray:
    """Corner (edge) matrices of elements ``x`` (E, n, 3): shape (E, corners, 3, 3), columns are edges."""
    c = CORNERS[kind]
    base = x[:, c[:, 0], :]
    edges = np.stack([x[:, c[:, k], :] - base for k in (1, 2, 3)], axis=-1)
    return edges


def ideal_corner_inverses(kind: str) -> FloatArray:
    """Inverse corner matrices of the ideal element, shape (corners, 3, 3)."""
    w = corner_matrices(IDEAL_ELEMENTS[kind][None], kind)[0]
    return np.linalg.inv(w)


@dataclass(frozen=True)
class GaussRule:
    """Shape-function derivatives at quadrature points in natural coordinates.

    ``dn`` has shape (Q, n_nodes, 3) (d N_a / d xi_k), ``weights`` (Q,) includes the reference-cell measure.
    """

    dn: FloatArray
    weights: FloatArray


def _hex_rule() -> GaussRule:
    signs = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
    g = 1.0 / np.sqrt(3.0)
    pts = np.array([[i, j, k] for i in (-g, g) for j in (-g, g) for k in (-g, g)])
    dn = np.empty((8, 8, 3))
    for q, xi in enumerate(pts):
        f = 1.0 + signs * xi  # (8,3)
        dn[q, :, 0] = signs[:, 0] * f[:, 1] * f[:, 2] / 8.0
        dn[q, :, 1] = signs[:, 1] * f[:, 0] * f[:, 2] / 8.0
        dn[q, :, 2] = signs[:, 2] * f[:, 0] * f[:, 1] / 8.0
    return GaussRule(dn, np.ones(8))


def _wedge_rule() -> GaussRule:
    tri = np.array([[1 / 6, 1 / 6], [2 / 3, 1 / 6], [1 / 6, 2 / 3]])
    g = 1.0 / np.sqrt(3.0)
    dn_list, w_list = [], []
    for xi, eta in tri:
        lam = np.array([1 - xi - eta, xi, eta])
        dlam = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
        for zeta in (-g, g):
            d = np.zeros((6, 3))
            for half, sgn in ((0, -1.0), (1, 1.0)):
                h = (1 + sgn * zeta) / 2
                d[3 * half : 3 * half + 3, 0:2] = dlam * h
                d[3 * half : 3 * half + 3, 2] = lam * sgn / 2
            dn_list.append(d)
            w_list.append(1.0 / 6.0)  # (1/2 triangle area)*(1/3 per point)*(weight 1 per line point)
    return GaussRule(np.array(dn_list), np.array(w_list))


def _tet_rule() -> GaussRule:
    d = np.array([[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    return GaussRule(d[None], np.array([1.0 / 6.0]))


_RULES = {"tet": _tet_rule, "wedge": _wedge_rule, "hex": _hex_rule}


def gauss_rule(kind: str) -> GaussRule:
    """Quadrature rule of element type ``kind`` (pyramids are not supported by the FE parts)."""
    if kind not in _RULES:
        raise InputError(f"element type {kind!r} is not supported for registration (use tet, wedge or hex)")
    return _RULES[kind]()


def elasticity_matrix(poisson: float) -> FloatArray:
    """Isotropic constitutive matrix D (6x6, Voigt xx yy zz xy yz zx, engineering shear), E = 1."""
    lam = poisson / ((1 + poisson) * (1 - 2 * poisson))
    mu = 1.0 / (2 * (1 + poisson))
    d = np.zeros((6, 6))
    d[:3, :3] = lam
    d[np.arange(3), np.arange(3)] += 2 * mu
    d[np.arange(3, 6), np.arange(3, 6)] = mu
    return d


def stiffness_matrices(x: FloatArray, kind: str, poisson: float = 0.3) -> tuple[FloatArray, FloatArray]:
    """Element stiffness matrices and volumes of elements at rest positions ``x`` (E, n, 3).

    Returns ``K`` (E, 3n, 3n) with node-major, xyz-minor DOF order and unit Young's modulus
    (units: metres, so ``u^T K u`` is in m^3 for displacements u in m), and ``volume`` (E,) in m^3.
    Elements with non-positive Jacobian at a quadrature point raise :class:`InputError`.
    """
    rule = gauss_rule(kind)
    n = x.shape[1]
    d = elasticity_matrix(poisson)
    jac = np.einsum("qak,eai->eqik", rule.dn, x)  # dX_i/dxi_k
    det = np.linalg.det(jac)
    if np.any(det <= 0):
        bad = int(np.unique(np.nonzero(det <= 0)[0]).size)
        raise InputError(f"{bad} {kind} element(s) have a non-positive Jacobian at rest; fix the node order")
    jinv = np.linalg.inv(jac)  # dxi_k/dX_i : (E,Q,k,i)
    grad = np.einsum("qak,eqki->eqai", rule.dn, jinv)  # dN_a/dX_i
    e_count, q_count = grad.shape[:2]
    b = np.zeros((e_count, q_count, 6, 3 * n))
    gx, gy, gz = grad[..., 0], grad[..., 1], grad[..., 2]
    b[:, :, 0, 0::3] = gx
    b[:, :, 1, 1::3] = gy
    b[:, :, 2, 2::3] = gz
    b[:, :, 3, 0::3] = gy
    b[:, :, 3, 1::3] = gx
    b[:, :, 4, 1::3] = gz
    b[:, :, 4, 2::3] = gy
    b[:, :, 5, 0::3] = gz
    b[:, :, 5, 2::3] = gx
    wdet = det * rule.weights[None, :]
    db = ((d @ b) * wdet[:, :, None, None]).reshape(e_count, q_count * 6, 3 * n)
    k = np.swapaxes(b.reshape(e_count, q_count * 6, 3 * n), 1, 2) @ db  # sum_q B_q^T D B_q w_q det_q
    return k, wdet.sum(axis=1)


def boundary_faces(cells: dict[str, IntArray]) -> IntArray:
    """Outward boundary triangles (F, 3) of a conforming volumetric mesh (quads split in two)."""
    faces_by_kind = {
        "tet": ([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]], []),
        "wedge": ([[0, 2, 1], [3, 4, 5]], [[0, 1, 4, 3], [1, 2, 5, 4], [2, 0, 3, 5]]),
        "hex": ([], [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]),
        "pyramid": ([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]], [[0, 3, 2, 1]]),
    }
    polys: list[IntArray] = []
    for kind, conn in cells.items():
        conn = np.asarray(conn, dtype=np.int64)
        if conn.size == 0:
            continue
        tris, quads = faces_by_kind[kind]
        for t in tris:
            polys.append(np.pad(conn[:, t], ((0, 0), (0, 1)), constant_values=-1))
        for q in quads:
            polys.append(conn[:, q])
    if not polys:
        return np.zeros((0, 3), dtype=np.int64)
    allf = np.concatenate(polys)
    key = np.sort(np.where(allf < 0, np.iinfo(np.int64).max, allf), axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = allf[counts[inverse.ravel()] == 1]
    tri = boundary[boundary[:, 3] < 0][:, :3]
    quad = boundary[boundary[:, 3] >= 0]
    return np.concatenate([tri, quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]]).astype(np.int64)
