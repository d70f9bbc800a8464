"""Uniform tensor-product B-spline lattices for free-form deformation (thesis eqs. 3.16-3.18).

A lattice has an ``origin`` (m), proper orthonormal ``axes`` (columns), a ``spacing`` (3,) m and a
number of ``cells`` (3,). A world point ``x`` has lattice coordinates
``u_k = axes[:, k] . (x - origin) / spacing_k`` in ``[0, cells_k]``. Control points are indexed
C-order over ``(i, j, k)``; with ``degree`` 1 (SPFFD) there are ``cells + 1`` per axis at
``u = 0..cells``, with ``degree`` 3 (cubic, the diffeomorphic baseline) ``cells + 3`` at
``u = -1..cells + 1``. In both cases the undeformed control points reproduce the identity map.

Injectivity (thesis §3.1.4 prescribes 1/3 of the spacing, after Choi & Lee 2000). For the *linear*
lattice that bound is not sufficient: with corner displacements of 0.29 h the trilinear map of a cell
degenerates (see the tests). A sufficient bound is the Lipschitz argument: if every control-point
displacement has Euclidean norm ``<= r`` then every column of the displacement gradient has norm
``<= 2 r / h_k``, so ``||grad d||_2 <= 2 r sqrt(sum_k h_k^-2) < 1`` makes ``x + d(x)`` injective on
the (convex) lattice box. :func:`injective_radius` returns that ``r`` for a ratio; the SPFFD default
ratio :data:`TRILINEAR_SAFE_RATIO` = 1/(2 sqrt 3) ~ 0.289 (of the spacing, for cubic cells) is the
largest with a guarantee. For the cubic lattice the Choi & Lee bound is per component: ``|d_k| <
h_k / 2.48`` (we use 0.4, as Rueckert et al. 2006).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from converter.errors import InputError
from converter.registration.elements import FloatArray, IntArray
from converter.registration.rigid import principal_frame

TRILINEAR_SAFE_RATIO = 1.0 / (2.0 * np.sqrt(3.0))
"""Largest control-point displacement / spacing for which a linear lattice is provably injective."""

CUBIC_SAFE_RATIO = 0.4
"""Per-component displacement / spacing bound of a cubic lattice (Choi & Lee 2000: 1/2.48)."""


def _basis_1d(t: FloatArray, degree: int) -> tuple[FloatArray, FloatArray]:
    """Values and derivatives (Q, degree + 1) of the uniform B-spline pieces at cell offsets t."""
    if degree == 1:
        return np.stack([1 - t, t], axis=1), np.stack([-np.ones_like(t), np.ones_like(t)], axis=1)
    if degree == 3:
        t2, t3 = t * t, t * t * t
        val = np.stack([(1 - t) ** 3, 3 * t3 - 6 * t2 + 4, -3 * t3 + 3 * t2 + 3 * t + 1, t3], axis=1) / 6.0
        der = np.stack([-3 * (1 - t) ** 2, 9 * t2 - 12 * t, -9 * t2 + 6 * t + 3, 3 * t2], axis=1) / 6.0
        return val, der
    raise InputError(f"lattice degree must be 1 or 3, got {degree}")


def _cell_and_offset(u: FloatArray, cells: int) -> tuple[IntArray, FloatArray]:
    i = np.clip(np.floor(u).astype(np.int64), 0, cells - 1)
    return i, u - i


@dataclass(frozen=True)
class Lattice:
    """A uniform B-spline lattice (see module docstring)."""

    origin: FloatArray
    axes: FloatArray
    spacing: FloatArray
    cells: IntArray
    degree: int = 1

    @property
    def shape(self) -> tuple[int, int, int]:
        extra = 1 if self.degree == 1 else 3
        return tuple(int(c) + extra for c in self.cells)  # type: ignore[return-value]

    @property
    def n_control(self) -> int:
        return int(np.prod(self.shape))

    @property
    def volume(self) -> float:
        return float(np.prod(self.spacing * self.cells))

    @cached_property
    def control_points(self) -> FloatArray:
        """Rest control-point positions (n_control, 3) m."""
        off = 0 if self.degree == 1 else -1
        grids = [np.arange(n) + off for n in self.shape]
        u = np.stack([g.ravel() for g in np.meshgrid(*grids, indexing="ij")], axis=1).astype(float)
        return self.from_lattice(u)

    def to_lattice(self, x: FloatArray) -> FloatArray:
        return (np.asarray(x) - self.origin) @ self.axes / self.spacing

    def from_lattice(self, u: FloatArray) -> FloatArray:
        return (u * self.spacing) @ self.axes.T + self.origin

    def _pieces(self, x: FloatArray, derivative: int | None = None) -> tuple[IntArray, FloatArray]:
        """Control indices (N, m) and weights (N, m) (or d/du_derivative weights)."""
        u = self.to_lattice(x)
        ids, ws = [], []
        for k in range(3):
            i, t = _cell_and_offset(u[:, k], int(self.cells[k]))
            val, der = _basis_1d(t, self.degree)
            ids.append(i[:, None] + np.arange(self.degree + 1))
            ws.append(der if derivative == k else val)
        ny, nz = self.shape[1], self.shape[2]
        idx = (ids[0][:, :, None, None] * ny + ids[1][:, None, :, None]) * nz + ids[2][:, None, None, :]
        w = ws[0][:, :, None, None] * ws[1][:, None, :, None] * ws[2][:, None, None, :]
        n = len(u)
        return idx.reshape(n, -1), w.reshape(n, -1)

    def basis(self, x: FloatArray, derivative: int | None = None) -> sp.csr_matrix:
        """Sparse (N, n_control) matrix B with deformed points ``B @ P`` (eq. 3.17)."""
        idx, w = self._pieces(np.asarray(x, dtype=float).reshape(-1, 3), derivative)
        n, m = idx.shape
        rows = np.repeat(np.arange(n), m)
        return sp.csr_matrix((w.ravel(), (rows, idx.ravel())), shape=(n, self.n_control))

    def cells_containing(self, x: FloatArray) -> IntArray:
        """Sorted flat indices (C-order over ``cells``) of the cells that contain points ``x``."""
        u = self.to_lattice(np.asarray(x, dtype=float).reshape(-1, 3))
        ijk = np.stack([_cell_and_offset(u[:, k], int(self.cells[k]))[0] for k in range(3)], axis=1)
        return np.unique(np.ravel_multi_index(ijk.T, tuple(int(c) for c in self.cells)))

    def cell_controls(self, cells: IntArray) -> IntArray:
        """Control-point indices (n_cells, (degree+1)^3) supporting the given flat cells."""
        ijk = np.stack(np.unravel_index(cells, tuple(int(c) for c in self.cells)), axis=1)
        r = np.arange(self.degree + 1)
        ny, nz = self.shape[1], self.shape[2]
        idx = ((ijk[:, 0, None, None, None] + r[:, None, None]) * ny + (ijk[:, 1, None, None, None] + r[None, :, None])) * nz + (
            ijk[:, 2, None, None, None] + r[None, None, :]
        )
        return idx.reshape(len(cells), -1)

    def smoothness(self, cells: IntArray | None = None) -> sp.csr_matrix:
        """Scalar matrix S (n_control, n_control): ``sum_c d_c^T S d_c = int ||grad d||^2 dV`` (eq. 3.18), m.

        The integral runs over the given flat ``cells`` (default: the whole lattice box).
        """
        if cells is None:
            cells = np.arange(int(np.prod(self.cells)))
        gl_t, gl_w = np.polynomial.legendre.leggauss(4)
        t = (gl_t + 1) / 2
        w = gl_w / 2
        val, der = _basis_1d(t, self.degree)
        m_loc = np.einsum("q,qa,qb->ab", w, val, val)
        g_loc = np.einsum("q,qa,qb->ab", w, der, der)
        h = self.spacing
        loc = (
            np.kron(g_loc, np.kron(m_loc, m_loc)) * (h[1] * h[2] / h[0])
            + np.kron(m_loc, np.kron(g_loc, m_loc)) * (h[0] * h[2] / h[1])
            + np.kron(m_loc, np.kron(m_loc, g_loc)) * (h[0] * h[1] / h[2])
        )
        ctrl = self.cell_controls(np.asarray(cells, dtype=np.int64))
        m = ctrl.shape[1]
        rows = np.repeat(ctrl, m, axis=1).ravel()
        cols = np.tile(ctrl, (1, m)).ravel()
        vals = np.tile(loc.ravel(), len(ctrl))
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.n_control, self.n_control))

    def jacobian_dets(self, control: FloatArray, samples: int = 3, cells: IntArray | None = None) -> FloatArray:
        """det of the deformation gradient at ``samples^3`` points per cell (cells,) x samples^3.

        ``control`` (n_control, 3) are deformed control points; ``cells`` flat cell indices to
        check (default all). Includes cell corners for ``samples >= 2``. Values are relative (1 for
        the undeformed lattice).
        """
        s = np.linspace(0.0, 1.0, samples) if samples > 1 else np.array([0.5])
        s = np.clip(s, 1e-9, 1 - 1e-9)
        if cells is None:
            cells = np.arange(int(np.prod(self.cells)))
        cells = np.asarray(cells, dtype=np.int64)
        # the sample offsets are the same in every cell, so are the 1D basis weights (S, degree + 1);
        # the tensor-product sums are done one axis at a time, cells last (contiguous)
        val, der = _basis_1d(s, self.degree)
        m = self.degree + 1
        pts = np.asarray(control, dtype=float)[self.cell_controls(cells)].reshape(len(cells), m, m, m, 3)
        pts = np.ascontiguousarray(np.moveaxis(pts, 0, -1))  # (m, m, m, 3 xyz, C)
        v0, d0 = _contract(pts, val, 0), _contract(pts, der, 0)
        v0v1 = _contract(v0, val, 1)
        # d x / d (local axis k) at every sample, (S, S, S, 3 xyz, C)
        a = _contract(_contract(d0, val, 1), val, 2) / self.spacing[0]
        b = _contract(_contract(v0, der, 1), val, 2) / self.spacing[1]
        c = _contract(v0v1, der, 2) / self.spacing[2]
        det = (
            a[:, :, :, 0] * (b[:, :, :, 1] * c[:, :, :, 2] - b[:, :, :, 2] * c[:, :, :, 1])
            - a[:, :, :, 1] * (b[:, :, :, 0] * c[:, :, :, 2] - b[:, :, :, 2] * c[:, :, :, 0])
            + a[:, :, :, 2] * (b[:, :, :, 0] * c[:, :, :, 1] - b[:, :, :, 1] * c[:, :, :, 0])
        )  # (S, S, S, C)
        # world deformation gradient F = [a b c] @ axes^T, so det F = det[a b c] det(axes)
        return det.reshape(-1, len(cells)).T * float(np.linalg.det(self.axes))


def _contract(t: FloatArray, w: FloatArray, axis: int) -> FloatArray:
    """Replace ``axis`` of ``t`` (length m) by S values ``sum_i w[s, i] t[..., i, ...]`` (w (S, m))."""
    shape = (1,) * axis + (-1,) + (1,) * (t.ndim - axis - 1)
    index: list[slice] = [slice(None)] * t.ndim
    out: FloatArray | None = None
    for i in range(w.shape[1]):
        index[axis] = slice(i, i + 1)
        term = w[:, i].reshape(shape) * t[tuple(index)]
        if out is None:
            out = term
        else:
            out += term
    assert out is not None
    return out


def fit_lattice(points: FloatArray, spacing: float, degree: int = 1, margin: float = 0.05, axes: FloatArray | None = None) -> Lattice:
    """Lattice of cubic cells of edge ``spacing`` (m) covering ``points`` (N, 3).

    Aligned with the principal axes of the points (thesis §3.1.4) unless ``axes`` is given; the box
    is grown by ``margin`` (fraction of each extent, at least 1 % of the spacing) on every side.
    """
    points = np.asarray(points, dtype=float)
    if spacing <= 0:
        raise InputError(f"lattice spacing must be positive, got {spacing}")
    c, ax = principal_frame(points) if axes is None else (points.mean(axis=0), np.asarray(axes, dtype=float))
    local = (points - c) @ ax
    lo, hi = local.min(axis=0), local.max(axis=0)
    pad = np.maximum(margin * (hi - lo), 0.01 * spacing)
    lo, hi = lo - pad, hi + pad
    cells = np.maximum(np.ceil((hi - lo) / spacing).astype(np.int64), 1)
    centre = (lo + hi) / 2
    start = centre - cells * spacing / 2
    return Lattice(c + start @ ax.T, ax, np.full(3, float(spacing)), cells, degree)


def injective_radius(lattice: Lattice, ratio: float = TRILINEAR_SAFE_RATIO) -> float:
    """Euclidean displacement bound ``ratio * sqrt(3) / sqrt(sum h_k^-2)`` (= ratio * h for cubes), m."""
    return float(ratio * np.sqrt(3.0) / np.sqrt(np.sum(lattice.spacing**-2.0)))


def clamp_ball(displacement: FloatArray, radius: float) -> tuple[FloatArray, np.ndarray]:
    """Scale displacements (n, 3) longer than ``radius`` back onto the ball; returns (d, clamped mask)."""
    norm = np.linalg.norm(displacement, axis=1)
    over = norm > radius
    out = displacement.copy()
    out[over] *= (radius / norm[over])[:, None]
    return out, over


def clamp_box(displacement: FloatArray, lattice: Lattice, ratio: float = CUBIC_SAFE_RATIO) -> tuple[FloatArray, np.ndarray]:
    """Clip each lattice-frame displacement component to ``ratio * spacing_k``; returns (d, clamped mask)."""
    local = displacement @ lattice.axes
    lim = ratio * lattice.spacing
    clipped = np.clip(local, -lim, lim)
    over = np.any(np.abs(local) > lim, axis=1)
    return clipped @ lattice.axes.T, over


def random_bounded_displacements(lattice: Lattice, ratio: float, rng: np.random.Generator) -> FloatArray:
    """Random control-point displacements uniform in the ball of radius ``injective_radius(ratio)``."""
    r = injective_radius(lattice, ratio)
    d = rng.normal(size=(lattice.n_control, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * (r * rng.uniform(size=(lattice.n_control, 1)) ** (1 / 3))
