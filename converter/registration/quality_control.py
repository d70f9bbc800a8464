"""Element-quality control energy (thesis §3.2.4, eqs. 3.20-3.21).

Each element ``e`` of a volumetric mesh is pulled toward its *ideal element* ``x^I_e = s R X + t``:
the ideal (mean ratio 1) element ``X`` of its type (:data:`elements.IDEAL_ELEMENTS`) transformed by
the similarity that best fits the current element (least squares over its nodes). The body force
of eq. 3.21 is ``f_e ~ alpha_e (x^I_e - x_e)``; its potential gives the quadratic

    E_quality = (1 / E) sum_e w_e alpha_e ||x_e - x^I_e||^2 / s_e^2

(``s_e`` is the ideal element's edge length, so each term is dimensionless), minimised
local/global like ASAP: the ideal elements are refitted (local step), then ``E_quality`` is a
quadratic in the nodes for the global step. The Gaussian weights and force magnitudes are

    w_e = exp(-eta_e^2 / (2 sigma_w^2)),  alpha_e = exp(-eta_e^2 / (2 sigma_f^2)),

with ``sigma_w = 0.25``, ``sigma_f = lambda / 2`` and ``lambda`` the 10th percentile of the current
mean ratios, capped at 0.5: poor elements get large weights and forces, good ones almost none.
The elastic part ``int sigma : eps`` of eq. 3.20 is the element's ASAP energy, which the SPFFD
already carries in E_shape, so it is not repeated here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from converter.quality import mean_ratio
from converter.registration.elements import ELEMENT_ORDER, IDEAL_ELEMENTS, FloatArray, IntArray
from converter.registration.rigid import proper_rotation


@dataclass(frozen=True)
class QualityControlConfig:
    """``weight`` of E_quality in the anatomy-transfer energy; Gaussian widths of §3.2.4."""

    weight: float = 1.0
    sigma_w: float = 0.25
    percentile: float = 10.0
    lambda_cap: float = 0.5
    release_shape: bool = True


IDEAL_TRIANGLE = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, np.sqrt(3.0) / 2, 0.0]])


def _triangle_eta(x: FloatArray) -> FloatArray:
    a = 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
    l2 = sum(np.sum((x[:, (k + 1) % 3] - x[:, k]) ** 2, axis=1) for k in range(3))
    return 4.0 * np.sqrt(3.0) * a / np.maximum(l2, 1e-300)


def fit_ideal_elements(x: FloatArray, kind: str) -> tuple[FloatArray, FloatArray]:
    """Best-fit similar ideal elements (E, n, 3) of elements ``x`` (E, n, 3) and their scales (E,).

    ``kind`` is an element type of :mod:`elements` or ``"tri"`` (equilateral triangle).
    """
    ideal = IDEAL_TRIANGLE if kind == "tri" else IDEAL_ELEMENTS[kind]
    a = ideal - ideal.mean(axis=0)
    c = x.mean(axis=1, keepdims=True)
    b = x - c
    cov = np.einsum("ai,eaj->eij", a, b)
    rot = proper_rotation(cov)
    s = np.einsum("eai,eij,aj->e", b, rot, a) / np.sum(a * a)
    s = np.maximum(s, 1e-12 * np.sqrt(np.mean(np.sum(b * b, axis=2), axis=1)) + 1e-300)
    xi = s[:, None, None] * np.einsum("eij,aj->eai", rot, a) + c
    return xi, s


@dataclass
class QualityControl:
    """Quality-control energy of one mesh: ``cells`` as in :mod:`elements`, or ``{"tri": faces}``
    for a triangle surface (ideal: equilateral; a triangle's orientation is not checked)."""

    cells: dict[str, IntArray]
    config: QualityControlConfig = field(default_factory=QualityControlConfig)
    n_nodes: int = 0
    _coef: list[FloatArray] = field(default_factory=list, init=False)
    _ideal: list[FloatArray] = field(default_factory=list, init=False)
    _kinds: list[tuple[str, IntArray]] = field(default_factory=list, init=False)
    eta: FloatArray = field(default_factory=lambda: np.zeros(0), init=False)
    factor: FloatArray = field(default_factory=lambda: np.zeros(0), init=False)
    _diag: FloatArray = field(default_factory=lambda: np.zeros(0), init=False)

    def __post_init__(self) -> None:
        kinds = ("tri",) + ELEMENT_ORDER
        self._kinds = [(k, np.asarray(self.cells[k])) for k in kinds if k in self.cells and len(self.cells[k])]
        self._count = sum(len(c) for _, c in self._kinds)

    def gaussian_factors(self, eta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Weights ``w_e`` and force magnitudes ``alpha_e`` for mean ratios ``eta``."""
        lam = min(float(np.percentile(eta, self.config.percentile)), self.config.lambda_cap)
        sigma_f = max(lam / 2.0, 1e-3)
        w = np.exp(-(eta**2) / (2 * self.config.sigma_w**2))
        alpha = np.exp(-(eta**2) / (2 * sigma_f**2))
        return w, alpha

    def local_step(self, x: FloatArray) -> None:
        """Refit ideal elements and Gaussian factors at node positions ``x`` (N, 3)."""
        etas, ideals, scales = [], [], []
        for kind, conn in self._kinds:
            xe = x[conn]
            eta = _triangle_eta(xe) if kind == "tri" else mean_ratio(x, conn, kind)
            xi, s = fit_ideal_elements(xe, kind)
            etas.append(eta)
            ideals.append(xi)
            scales.append(s)
        self.eta = np.concatenate(etas)
        w, alpha = self.gaussian_factors(self.eta)
        self.factor = w * alpha
        coef = w * alpha / np.concatenate(scales) ** 2 / max(self._count, 1)
        self._coef, self._ideal = [], []
        start = 0
        for (kind, conn), xi in zip(self._kinds, ideals):
            self._coef.append(coef[start : start + len(conn)])
            self._ideal.append(xi)
            start += len(conn)
        d = np.zeros(self.n_nodes)
        for (kind, conn), c in zip(self._kinds, self._coef):
            d += np.bincount(conn.ravel(), weights=np.repeat(c, conn.shape[1]), minlength=self.n_nodes)
        self._diag = d

    def energy(self, x: FloatArray) -> float:
        return float(sum(np.sum(c[:, None] * np.sum((x[conn] - xi) ** 2, axis=2)) for (k, conn), c, xi in zip(self._kinds, self._coef, self._ideal)))

    def diagonal(self) -> FloatArray:
        """Per-node coefficient (N,): ``H = diag(d) kron I3`` (zero before the first local step)."""
        return self._diag if len(self._diag) == self.n_nodes else np.zeros(self.n_nodes)

    def rhs(self) -> FloatArray:
        """b (N, 3) with ``E = x^T H x - 2 b^T x + const``."""
        b = np.zeros((self.n_nodes, 3))
        for (kind, conn), c, xi in zip(self._kinds, self._coef, self._ideal):
            np.add.at(b, conn.ravel(), (c[:, None, None] * xi).reshape(-1, 3))
        return b

    def hessian_apply(self, v: FloatArray) -> FloatArray:
        return self.diagonal()[:, None] * v

    def scalar_hessian(self) -> sp.csr_matrix:
        """The xyz-averaged part (N, N) of ``H`` (``H`` is already ``diag(d) kron I3``)."""
        return sp.diags(self.diagonal(), format="csr")
