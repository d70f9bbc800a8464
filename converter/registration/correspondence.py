"""Correspondence pairs and the anisotropic correspondence energy (thesis §3.1.2, eqs. 3.3-3.5).

A pair ``c`` has a source point ``v_c = sum_k beta_ck x_k`` (a node, or a barycentric point of a
source triangle), a target point ``t_c`` and a precision ``Cov_c^-1`` with

    Cov_c = R_c diag(eps, 1, 1) R_c^T            (3.4)

where the first column of ``R_c`` is the target-surface normal at ``t_c``: the pair is stiff along
the normal (variance ``eps``) and slides in the tangent plane (unit variance).

Pairs are built in both directions each iteration: every source vertex is projected to the
target (*forward*) and a fixed sample of target vertices is projected to the current source
surface (*reverse*). Robustness to partial targets and outliers - a pair is rejected when

* its distance exceeds ``distance_factor`` x the median distance of its direction (and
  ``min_reject_distance`` x the length scale),
* the source and target normals differ by more than ``max_normal_angle_deg``, or
* (forward) the closest target point lies on an open boundary edge of the target, or
  (reverse) on an open boundary edge of the source.

The energy is normalised: each direction contributes the mean of its pairs' Mahalanobis terms,
halved, divided by ``length_scale^2``; landmarks count ``Landmarks.weight`` forward pairs each.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from converter.registration.elements import FloatArray, IntArray
from converter.registration.meshes import Landmarks
from converter.registration.proximity import TriangleMeshIndex, vertex_normals


@dataclass(frozen=True)
class CorrespondenceConfig:
    """Correspondence settings (see module docstring). ``normal_variance`` is eps of eq. 3.4."""

    normal_variance: float = 0.05
    max_normal_angle_deg: float = 60.0
    distance_factor: float = 3.0
    min_reject_distance: float = 0.05
    reverse_samples: int = 2000
    reject_boundary: bool = True
    seed: int = 0


@dataclass(frozen=True)
class Pairs:
    """A set of pairs: ``matrix`` (C, N) barycentric rows, ``targets`` (C, 3) m, ``precision``
    (C, 3, 3) and per-pair ``weights`` (C,) (normalisation included)."""

    matrix: sp.csr_matrix
    targets: FloatArray
    precision: FloatArray
    weights: FloatArray

    @property
    def count(self) -> int:
        return len(self.targets)

    def residuals(self, x: FloatArray) -> FloatArray:
        return self.matrix @ x - self.targets

    def energy(self, x: FloatArray) -> float:
        r = self.residuals(x)
        return float(np.einsum("c,ci,cij,cj->", self.weights, r, self.precision, r))

    def _blocks(self) -> sp.csr_matrix:
        c = self.count
        wp = self.precision * self.weights[:, None, None]
        rows = np.repeat(np.arange(3 * c).reshape(c, 3), 3, axis=1)
        cols = np.tile(np.arange(3 * c).reshape(c, 3), (1, 3))
        return sp.csr_matrix((wp.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * c, 3 * c))

    def expanded_matrix(self) -> sp.csr_matrix:
        """``matrix kron I3`` (3C, 3N)."""
        return sp.kron(self.matrix, sp.identity(3), format="csr")

    def hessian(self) -> sp.csr_matrix:
        """H (3N, 3N) with ``E = x^T H x - 2 b^T x + const``."""
        w3 = self.expanded_matrix()
        return (w3.T @ self._blocks() @ w3).tocsr()

    def scalar_hessian(self) -> sp.csr_matrix:
        """The xyz-averaged part (N, N) of ``H``, ``sum_k H[k::3, k::3] / 3``."""
        d = self.weights * np.trace(self.precision, axis1=1, axis2=2) / 3.0
        return (self.matrix.T @ sp.diags(d) @ self.matrix).tocsr()

    def rhs(self) -> FloatArray:
        """b (N, 3)."""
        f = np.einsum("c,cij,cj->ci", self.weights, self.precision, self.targets)
        return np.asarray(self.matrix.T @ f)

    @cached_property
    def _weighted_precision(self) -> FloatArray:
        return self.precision * self.weights[:, None, None]

    @cached_property
    def _matrix_t(self) -> sp.csr_matrix:
        return sp.csr_matrix(self.matrix.T)

    def hessian_apply(self, v: FloatArray) -> FloatArray:
        """``H v`` for v (N, 3)."""
        r = self.matrix @ v
        return np.asarray(self._matrix_t @ (self._weighted_precision @ r[:, :, None])[:, :, 0])

    def compose(self, basis: sp.csr_matrix) -> "Pairs":
        """The same pairs with source points ``matrix @ basis @ p`` (e.g. through an FFD)."""
        return Pairs(sp.csr_matrix(self.matrix @ basis), self.targets, self.precision, self.weights)

    @staticmethod
    def concat(parts: list["Pairs"]) -> "Pairs":
        parts = [p for p in parts if p.count]
        if not parts:
            raise ValueError("no pairs")
        return Pairs(
            sp.vstack([p.matrix for p in parts]).tocsr(),
            np.concatenate([p.targets for p in parts]),
            np.concatenate([p.precision for p in parts]),
            np.concatenate([p.weights for p in parts]),
        )


def normal_precision(normals: FloatArray, eps: float) -> FloatArray:
    """Inverse covariance (C, 3, 3) of eq. 3.4 for unit target normals (C, 3)."""
    nn = np.einsum("ci,cj->cij", normals, normals)
    return nn / eps + (np.eye(3)[None] - nn)


def _keep(dist: FloatArray, cos: FloatArray, boundary: np.ndarray, cfg: CorrespondenceConfig, length_scale: float) -> np.ndarray:
    limit = max(cfg.distance_factor * float(np.median(dist)), cfg.min_reject_distance * length_scale)
    keep = (dist <= limit) & (cos >= np.cos(np.radians(cfg.max_normal_angle_deg)))
    if cfg.reject_boundary:
        keep &= ~boundary
    return keep


def forward_pairs(x: FloatArray, faces: IntArray, target: TriangleMeshIndex, cfg: CorrespondenceConfig, length_scale: float) -> Pairs:
    """Source vertices ``x`` (N, 3) (surface ``faces``) projected on the target."""
    cp = target.query(x)
    n_src = vertex_normals(x, faces)
    cos = np.einsum("ci,ci->c", n_src, cp.normal)
    used = np.zeros(len(x), dtype=bool)
    used[faces.ravel()] = True
    keep = _keep(cp.distance[used], cos[used], cp.on_boundary[used], cfg, length_scale)
    idx = np.nonzero(used)[0][keep]
    c = len(idx)
    mat = sp.csr_matrix((np.ones(c), (np.arange(c), idx)), shape=(c, len(x)))
    w = np.full(c, 0.5 / (max(c, 1) * length_scale**2))
    return Pairs(mat, cp.point[idx], normal_precision(cp.normal[idx], cfg.normal_variance), w)


def reverse_pairs(
    x: FloatArray,
    faces: IntArray,
    samples: FloatArray,
    sample_normals: FloatArray,
    cfg: CorrespondenceConfig,
    length_scale: float,
    source: TriangleMeshIndex | None = None,
) -> Pairs:
    """Target sample points (S, 3) with normals projected on the current source surface.

    ``source``: an index of the source surface (any vertex positions, ``k`` 2) whose topology is
    reused (:meth:`TriangleMeshIndex.moved`); default: built from ``x`` and ``faces``.
    """
    src = TriangleMeshIndex(x, faces, k=2) if source is None else source.moved(x)
    cp = src.query(samples)
    cos = np.einsum("ci,ci->c", cp.normal, sample_normals)
    keep = _keep(cp.distance, cos, cp.on_boundary, cfg, length_scale)
    face, bary = cp.face[keep], cp.bary[keep]
    c = len(face)
    rows = np.repeat(np.arange(c), 3)
    mat = sp.csr_matrix((bary.ravel(), (rows, faces[face].ravel())), shape=(c, len(x)))
    w = np.full(c, 0.5 / (max(c, 1) * length_scale**2))
    return Pairs(mat, samples[keep], normal_precision(sample_normals[keep], cfg.normal_variance), w)


def landmark_pairs(landmarks: Landmarks, n_nodes: int, per_pair_weight: float) -> Pairs:
    """Isotropic landmark pairs, each weighted ``landmarks.weight * per_pair_weight``."""
    idx = np.asarray(landmarks.indices, dtype=np.int64)
    c = len(idx)
    mat = sp.csr_matrix((np.ones(c), (np.arange(c), idx)), shape=(c, n_nodes))
    prec = np.tile(np.eye(3), (c, 1, 1))
    return Pairs(mat, np.asarray(landmarks.targets, dtype=float), prec, np.full(c, landmarks.weight * per_pair_weight))


def fixed_target_pairs(
    node_ids: IntArray, targets: FloatArray, normals: FloatArray, n_nodes: int, eps: float, length_scale: float
) -> Pairs:
    """Pairs with fixed targets (E_corr', eq. 3.5): nodes ``node_ids`` to ``targets`` with target normals."""
    c = len(node_ids)
    mat = sp.csr_matrix((np.ones(c), (np.arange(c), node_ids)), shape=(c, n_nodes))
    return Pairs(mat, targets, normal_precision(normals, eps), np.full(c, 1.0 / (max(c, 1) * length_scale**2)))


def sample_target(target: TriangleMeshIndex, count: int, seed: int) -> tuple[FloatArray, FloatArray]:
    """A fixed, seeded sample of target vertices (S, 3) and their unit normals."""
    n = len(target.vertices)
    if count >= n:
        idx = np.arange(n)
    else:
        idx = np.sort(np.random.default_rng(seed).choice(n, count, replace=False))
    keep = ~target.boundary[idx]
    idx = idx[keep]
    return target.vertices[idx], target.normals[idx]
