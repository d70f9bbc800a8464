"""Step 2, deformation transfer by Structure-Preserving Free-Form Deformation (thesis §3.1.4).

All source components are embedded in one B-spline lattice (:mod:`lattice`) whose control points
``p`` are the unknowns: a component's nodes move as ``x'_M = B_M p`` (eq. 3.17). The energy is

    E_DF = E_corr' + w_reg (E_smooth + sum_M w_M E_shape(M)) [+ w_q E_quality]   (3.2, 3.18, 3.19, 3.20)

* ``E_corr'`` - fixed-target anisotropic pairs from step 1 (eq. 3.5);
* ``E_smooth`` - ``int ||grad d||^2 dV`` of the lattice displacement *of the current level* over the
  cells that contain nodes, divided by their volume (eq. 3.18); control points that support no
  such cell do not move (they influence no node) and are left out of the unknowns;
* ``E_shape(M)`` - the ASAP energy of component M measured against its *template* rest shape,
  through the FFD (eq. 3.19), with ``w_M`` = 1.0 for components with target geometry, 3.0 otherwise;
* ``E_quality`` - optional element-quality control of volumetric components (§3.2.4).

Optimisation: local/global alternation. Each iteration updates the ASAP similarities (and ideal
elements) at ``x'_M = B_M p``, assembles each component's node-space Hessian (pairs + shape +
quality; the shape part on a sparsity pattern fixed at setup), then decreases the quadratic in
``p`` by preconditioned conjugate gradients with products ``B^T H B v + w S v``; the
preconditioner is the level's Hessian (or its xyz-averaged part) factorised once per level
(SuperLU), or its Jacobi diagonal, so an iteration costs sparse products only. Every control point displacement is
then bounded (ball of :func:`lattice.injective_radius` for the linear lattice; per-component box
for the cubic baseline) - clamped points are held and the others re-solved once.

Coarse-to-fine (composite FFD): a level ends when E_DF decreases by less than ``stall_tol``
(relative) per iteration or after ``level_iterations``; the next level fits a new lattice with half
the spacing to the *deformed* components (principal axes of their current nodes). E_smooth is reset
(new rest lattice) while E_shape keeps its template reference, so shape energy accumulates over
levels. Each level's map is injective under the bound, hence so is their composition.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from converter.errors import InputError
from converter.registration.asap import AsapModel, VolumeAsap, asap_for
from converter.registration.correspondence import Pairs
from converter.registration.elements import FloatArray
from converter.registration.lattice import (
    CUBIC_SAFE_RATIO,
    TRILINEAR_SAFE_RATIO,
    Lattice,
    clamp_ball,
    clamp_box,
    fit_lattice,
    injective_radius,
)
from converter.registration.meshes import Component
from converter.registration.pcg import pcg
from converter.registration.quality_control import QualityControl, QualityControlConfig
from converter.registration.rigid import principal_frame
from converter.registration.timing import ProgressFn, Timings, no_progress
from converter.sparse import factor_spd

Monitor = Callable[[dict[str, FloatArray]], dict[str, float]]
"""Called with the current node positions of every component after each iteration; returns
metrics recorded in the history (and seen by the stop criterion)."""

StopFn = Callable[[dict[str, float]], bool]

PRECONDITIONERS = ("full", "scalar", "jacobi")


@dataclass(frozen=True)
class FfdConfig:
    """Settings of the FFD deformation transfer. Defaults are the SPFFD of the thesis.

    ``initial_cells`` cells along the largest principal extent at level 0 (then halving spacing);
    ``bound`` "ball" (Euclidean, linear lattices) or "box" (per component, cubic lattices) with
    ``bound_ratio`` of the spacing - default 1/(2 sqrt 3) (provably injective for a trilinear
    lattice, see :mod:`lattice`); ``bound_ratio=1/3`` restores the thesis's value, which is not
    sufficient (a counterexample inverts at ~0.29 h); ``shape`` false drops E_shape (the
    diffeomorphic baseline).

    ``repeat_finest``: once the finest of the ``max_levels`` spacings ends (stall or
    ``level_iterations``), fit a new lattice of that spacing to the deformed components and go on
    (composite FFD, at most ``max_repeats`` times) - each level's displacement is bounded, so this
    lifts the per-level cap of ~0.29 h without losing injectivity. ``preconditioner``: ``"full"``
    factorises the level's 3n x 3n Hessian, ``"scalar"`` its xyz-averaged n x n part (much cheaper
    on fine lattices; use more ``pcg_iterations``); both are factorised once per level.
    ``"jacobi"`` is the diagonal of the xyz-averaged Hessian, refreshed every iteration, with
    ``jacobi_iterations`` CG steps instead of ``pcg_iterations``: no factorisation at all, and on
    the fine lattices of the real cases, whose Hessian is close to diagonally dominant, CG
    converges about as fast per step as with the factorised preconditioners.
    """

    degree: int = 1
    w_reg: float = 0.05
    shape: bool = True
    bound: str = "ball"
    bound_ratio: float = TRILINEAR_SAFE_RATIO
    initial_cells: int = 2
    max_levels: int = 5
    max_iterations: int = 300
    level_iterations: int = 80
    min_level_iterations: int = 3
    stall_tol: float = 2e-3
    margin: float = 0.05
    pcg_iterations: int = 3
    quality: QualityControlConfig | None = None
    run_all_iterations: bool = False
    repeat_finest: bool = False
    max_repeats: int = 1000
    preconditioner: str = "full"
    jacobi_iterations: int = 20

    def __post_init__(self) -> None:
        if self.bound not in ("ball", "box"):
            raise InputError(f"bound must be 'ball' or 'box', got {self.bound!r}")
        if self.preconditioner not in PRECONDITIONERS:
            raise InputError(f"preconditioner must be one of {PRECONDITIONERS}, got {self.preconditioner!r}")


def diffeomorphic_config(**overrides: object) -> FfdConfig:
    """Cubic B-spline composite FFD without shape energy, Choi-Lee box bound (Rueckert et al. 2006)."""
    base = dict(degree=3, shape=False, bound="box", bound_ratio=CUBIC_SAFE_RATIO, quality=None)
    base.update(overrides)
    return FfdConfig(**base)  # type: ignore[arg-type]


@dataclass(frozen=True)
class LevelInfo:
    """One lattice level: ``spacing`` m, ``cells``, ``iterations`` run, the largest control-point
    displacement as a fraction of the spacing, and the minimum relative Jacobian determinant of
    the level's lattice map sampled at 27 points per cell (> 0: no cell inverted)."""

    level: int
    spacing: float
    cells: tuple[int, int, int]
    iterations: int
    max_displacement_ratio: float
    min_jacobian: float


@dataclass
class FfdResult:
    """Deformed nodes per component (m), per-iteration history, levels and timings."""

    positions: dict[str, FloatArray]
    history: list[dict[str, float]]
    levels: list[LevelInfo]
    timings: Timings
    stopped: bool = False


@dataclass
class _NodeTerms:
    """The node-space terms of one component: its shape and quality models and the Hessian of its
    fixed-target pairs (3N x 3N and xyz-averaged N x N; constant over the whole transfer)."""

    component: Component
    asap: AsapModel | None
    quality: QualityControl | None
    pairs_hessian: sp.csr_matrix
    pairs_scalar: sp.csr_matrix

    @staticmethod
    def of(component: Component, asap: AsapModel | None, quality: QualityControl | None, pairs: Pairs | None) -> "_NodeTerms":
        n = len(component.nodes)
        if pairs is None or not pairs.count:
            return _NodeTerms(component, asap, quality, sp.csr_matrix((3 * n, 3 * n)), sp.csr_matrix((n, n)))
        return _NodeTerms(component, asap, quality, pairs.hessian(), pairs.scalar_hessian())


@dataclass
class _Embedded:
    """One component in the current lattice: ``x = basis @ p`` and its node-space Hessian
    (``node_hessian``, refreshed by :meth:`_LevelProblem.refresh` after every local step)."""

    terms: _NodeTerms
    basis: sp.csr_matrix
    basis_t: sp.csr_matrix
    node_hessian: sp.csr_matrix | None = None

    @property
    def component(self) -> Component:
        return self.terms.component

    @property
    def asap(self) -> AsapModel | None:
        return self.terms.asap

    @property
    def quality(self) -> QualityControl | None:
        return self.terms.quality


class _LevelProblem:
    """The quadratic of one iteration on one level (control points ``p`` flat, 3 n_control)."""

    def __init__(self, embedded: list[_Embedded], pairs: Pairs, lattice: Lattice, cells: np.ndarray, active: np.ndarray, cfg: FfdConfig) -> None:
        self.embedded = embedded
        self.pairs = pairs
        self.lattice = lattice
        self.cfg = cfg
        self.active = active
        self.p0 = lattice.control_points[active].copy()
        volume = len(cells) * float(np.prod(lattice.spacing))
        self.smooth = sp.csr_matrix(lattice.smoothness(cells)[active][:, active]) / volume
        self.n = len(active)

    def energy(self, p: FloatArray) -> float:
        return sum(self.energy_terms(p).values())

    def energy_terms(self, p: FloatArray) -> dict[str, float]:
        p = p.reshape(-1, 3)
        d = p - self.p0
        w = self.cfg.w_reg
        terms = {"e_corr": self.pairs.energy(p), "e_smooth": w * float(np.einsum("ci,ci->", d, self.smooth @ d)), "e_shape": 0.0, "e_quality": 0.0}
        for em in self.embedded:
            x = em.basis @ p
            if em.asap is not None:
                terms["e_shape"] += w * em.component.weight * em.asap.energy(x)
            if em.quality is not None:
                terms["e_quality"] += em.quality.config.weight * em.quality.energy(x)
        return terms

    def refresh(self) -> None:
        """Assemble each component's node-space Hessian (pairs + shape + quality) for the current
        local-step state; :meth:`apply` then costs sparse products only."""
        w = self.cfg.w_reg
        for em in self.embedded:
            h = em.terms.pairs_hessian
            if em.asap is not None:
                h = h + (w * em.component.weight) * em.asap.hessian_matrix()
            if em.quality is not None:
                h = h + sp.diags(np.repeat(em.quality.config.weight * em.quality.diagonal(), 3))
            em.node_hessian = sp.csr_matrix(h)

    def apply(self, v: FloatArray) -> FloatArray:
        """Hessian-vector product (flat 3n) at the state of the last :meth:`refresh`."""
        v = v.reshape(-1, 3)
        out = self.cfg.w_reg * (self.smooth @ v)
        for em in self.embedded:
            assert em.node_hessian is not None
            y = em.node_hessian @ (em.basis @ v).ravel()
            out += em.basis_t @ y.reshape(-1, 3)
        return out.ravel()

    def rhs(self) -> FloatArray:
        w = self.cfg.w_reg
        out = self.pairs.rhs() + w * (self.smooth @ self.p0)
        for em in self.embedded:
            acc = np.zeros((em.basis.shape[0], 3))
            if em.asap is not None:
                acc += w * em.component.weight * em.asap.rhs()
            if em.quality is not None:
                acc += em.quality.config.weight * em.quality.rhs()
            out += em.basis_t @ acc
        return out.ravel()

    def _node_scalar(self, em: _Embedded) -> sp.csr_matrix:
        """xyz-averaged node-space Hessian (N, N) of one component."""
        w = self.cfg.w_reg
        out = em.terms.pairs_scalar
        if em.asap is not None:
            out = out + (w * em.component.weight) * em.asap.scalar_hessian()
        if em.quality is not None:
            out = out + em.quality.config.weight * em.quality.scalar_hessian()
        return sp.csr_matrix(out)

    def scalar_hessian(self) -> sp.csc_matrix:
        """The xyz-averaged part (n, n) of the Hessian, ``sum_k A[k::3, k::3] / 3``, built directly."""
        a = self.cfg.w_reg * self.smooth
        for em in self.embedded:
            a = a + em.basis_t @ self._node_scalar(em) @ em.basis
        a = sp.csc_matrix(a)
        shift = 1e-9 * float(np.abs(a.diagonal()).mean() or 1.0)
        return a + shift * sp.identity(a.shape[0], format="csc")

    def scalar_diagonal(self) -> FloatArray:
        """The diagonal (n,) of :meth:`scalar_hessian` without forming it."""
        d = self.cfg.w_reg * self.smooth.diagonal()
        for em in self.embedded:
            d += np.asarray((self._node_scalar(em) @ em.basis).multiply(em.basis).sum(axis=0)).ravel()
        return d + 1e-9 * float(np.abs(d).mean() or 1.0)

    def hessian_matrix(self) -> sp.csc_matrix:
        """The full Hessian (3n, 3n) at the state of the last :meth:`refresh`."""
        a = self.cfg.w_reg * sp.kron(self.smooth, sp.identity(3))
        for em in self.embedded:
            b3 = sp.kron(em.basis, sp.identity(3), format="csr")
            a = a + b3.T @ em.node_hessian @ b3
        a = sp.csc_matrix(a)
        shift = 1e-9 * float(np.abs(a.diagonal()).mean() or 1.0)
        return a + shift * sp.identity(a.shape[0], format="csc")


def _clamp(p: FloatArray, problem: _LevelProblem, radius: float, cfg: FfdConfig) -> tuple[FloatArray, np.ndarray]:
    d = p.reshape(-1, 3) - problem.p0
    if cfg.bound == "ball":
        d, over = clamp_ball(d, radius)
    else:
        d, over = clamp_box(d, problem.lattice, cfg.bound_ratio)
    return (problem.p0 + d).ravel(), over


def _level_spacing(points: FloatArray, cfg: FfdConfig, level: int) -> float:
    """Cubic-cell spacing (m) of ``level``: the largest principal extent over ``initial_cells * 2^level``."""
    c, axes = principal_frame(points)
    extent = float(np.ptp((points - c) @ axes, axis=0).max())
    return extent * (1 + 2 * cfg.margin) / (cfg.initial_cells * 2**level)


def transfer(
    components: list[Component],
    pairs: dict[str, Pairs],
    config: FfdConfig | None = None,
    monitor: Monitor | None = None,
    stop: StopFn | None = None,
    progress: ProgressFn = no_progress,
    start: dict[str, FloatArray] | None = None,
) -> FfdResult:
    """Deform all ``components`` by (SP)FFD so that the pairs are met.

    ``pairs[name]`` are fixed-target pairs over that component's nodes (E_corr'). ``start`` gives
    initial node positions (default: the components' nodes, which are also the ASAP rest shapes).
    The run ends after ``max_iterations``, when ``stop(metrics)`` is true, or when the finest level
    stalls (unless ``run_all_iterations``, which keeps iterating on the finest level).
    """
    cfg = config or FfdConfig()
    timings = Timings()
    pos = {c.name: np.array(start[c.name] if start and c.name in start else c.nodes, dtype=float) for c in components}
    node_terms: dict[str, _NodeTerms] = {}
    for c in components:
        with timings.measure("ffd.setup", -1, c.name):
            asap = asap_for(c.nodes, c.triangles, c.cells) if cfg.shape else None
            qcells = c.cells if c.cells is not None else {"tri": c.triangles}
            quality = QualityControl(qcells, cfg.quality, n_nodes=len(c.nodes)) if cfg.quality is not None else None
            node_terms[c.name] = _NodeTerms.of(c, asap, quality, pairs.get(c.name))
    history: list[dict[str, float]] = []
    levels: list[LevelInfo] = []
    iteration = 0
    stopped = False
    level = 0
    while iteration < cfg.max_iterations:
        refine = min(level, cfg.max_levels - 1)
        finest = refine == cfg.max_levels - 1
        last_allowed = finest and (not cfg.repeat_finest or level - refine >= cfg.max_repeats)
        allx = np.concatenate([pos[c.name] for c in components])
        with timings.measure("ffd.lattice", level, "all"):
            lattice = fit_lattice(allx, _level_spacing(allx, cfg, refine), cfg.degree, cfg.margin)
            cells = lattice.cells_containing(allx)
            active = np.unique(lattice.cell_controls(cells))
            embedded = []
            for c in components:
                b = sp.csr_matrix(lattice.basis(pos[c.name])[:, active])
                embedded.append(_Embedded(node_terms[c.name], b, sp.csr_matrix(b.T)))
            level_pairs = Pairs.concat([pairs[e.component.name].compose(e.basis) for e in embedded if e.component.name in pairs])
            problem = _LevelProblem(embedded, level_pairs, lattice, cells, active, cfg)
            radius = injective_radius(lattice, cfg.bound_ratio)
        p = problem.p0.ravel().copy()
        _local_steps(embedded, p, timings, level)
        with timings.measure("ffd.precondition", level, "all"):
            problem.refresh()
            precond = _Preconditioner(problem, cfg)
        prev_e: float | None = None
        it_level = 0
        while iteration < cfg.max_iterations:
            if it_level > 0:
                _local_steps(embedded, p, timings, level)
            with timings.measure("ffd.global", level, "all"):
                if it_level > 0:
                    problem.refresh()
                precond.refresh()
                b = problem.rhs()
                p = pcg(problem.apply, b, p, precond, precond.iterations).x
                p, over = _clamp(p, problem, radius, cfg)
                if over.any():
                    free = np.repeat(~over, 3)
                    p = pcg(problem.apply, b, p, precond, precond.iterations, free=free).x
                    p, _ = _clamp(p, problem, radius, cfg)
            with timings.measure("ffd.energy", level, "all"):
                terms = problem.energy_terms(p)
            e = sum(terms.values())
            iteration += 1
            it_level += 1
            record: dict[str, float] = {"iteration": iteration, "level": level, "e_df": e, **terms}
            if monitor is not None:
                with timings.measure("ffd.monitor", level, "all"):
                    record.update(monitor({em.component.name: em.basis @ p.reshape(-1, 3) for em in embedded}))
            history.append(record)
            progress("deformation transfer", iteration, cfg.max_iterations)
            if stop is not None and stop(record):
                stopped = True
                break
            stalled = prev_e is not None and (prev_e - e) <= cfg.stall_tol * abs(prev_e)
            prev_e = e
            if it_level >= cfg.level_iterations or (stalled and it_level >= cfg.min_level_iterations):
                if not (last_allowed and cfg.run_all_iterations):
                    break
        pmat = p.reshape(-1, 3)
        for em in embedded:
            pos[em.component.name] = em.basis @ pmat
        with timings.measure("ffd.verify", level, "all"):
            full = lattice.control_points.copy()
            full[active] = pmat
            dets = lattice.jacobian_dets(full, samples=3, cells=_touched_cells(lattice, active))
        disp = np.linalg.norm(pmat - problem.p0, axis=1).max() / float(lattice.spacing.min())
        levels.append(LevelInfo(level, float(lattice.spacing[0]), tuple(int(c) for c in lattice.cells), it_level, float(disp), float(dets.min())))  # type: ignore[arg-type]
        level += 1
        if stopped or last_allowed:
            break
    return FfdResult(pos, history, levels, timings, stopped)


class _Preconditioner:
    """The PCG preconditioner of one level (see :class:`FfdConfig`): a factorisation made once per
    level, or the Jacobi diagonal refreshed by :meth:`refresh` after every local step."""

    def __init__(self, problem: _LevelProblem, cfg: FfdConfig) -> None:
        kind = cfg.preconditioner
        self.kind = kind
        self.problem = problem
        self.iterations = cfg.jacobi_iterations if kind == "jacobi" else cfg.pcg_iterations
        self._solve = None if kind == "jacobi" else _factorise(problem, kind)
        self._inverse = np.zeros(0)

    def refresh(self) -> None:
        if self.kind == "jacobi":
            self._inverse = np.repeat(1.0 / self.problem.scalar_diagonal(), 3)

    def __call__(self, r: FloatArray) -> FloatArray:
        return self._solve(r) if self._solve is not None else self._inverse * r


def _factorise(problem: _LevelProblem, kind: str) -> Callable[[FloatArray], FloatArray]:
    """Preconditioner of one level: the level's Hessian (``"full"``) or its xyz-decoupled scalar
    part ``sum_k H[k::3, k::3] / 3`` (``"scalar"``, 9x fewer nonzeros), factorised once (SuperLU)."""
    if kind == "full":
        return factor_spd(problem.hessian_matrix()).solve
    lu = factor_spd(problem.scalar_hessian())

    def solve(r: FloatArray) -> FloatArray:
        return lu.solve(r.reshape(-1, 3)).ravel()

    return solve


def _touched_cells(lattice: Lattice, active: np.ndarray) -> np.ndarray:
    """Flat indices of the lattice cells supported by at least one of the ``active`` control points."""
    shape = lattice.shape
    ijk = np.stack(np.unravel_index(active, shape), axis=1)
    r = np.arange(-lattice.degree, 1)
    off = np.stack([g.ravel() for g in np.meshgrid(r, r, r, indexing="ij")], axis=1)
    c = (ijk[:, None, :] + off[None]).reshape(-1, 3)
    c = c[np.all((c >= 0) & (c < lattice.cells), axis=1)]
    return np.unique(np.ravel_multi_index(c.T, tuple(int(v) for v in lattice.cells)))


def _local_steps(embedded: list[_Embedded], p: FloatArray, timings: Timings, level: int) -> None:
    pm = p.reshape(-1, 3)
    for em in embedded:
        if em.asap is None and em.quality is None:
            continue
        x = em.basis @ pm
        if em.asap is not None:
            with timings.measure("ffd.local", level, em.component.name):
                em.asap.local_step(x)
        if em.quality is not None:
            with timings.measure("ffd.quality", level, em.component.name):
                em.quality.local_step(x)
                if em.quality.config.release_shape and isinstance(em.asap, VolumeAsap):
                    em.asap.set_multipliers(1.0 - em.quality.factor)
