"""MuJoCo's effective metric A of the discrete step, as a sparse matrix (the Hessian of its Newton solve).

Under ``integrator="discrete"`` with the Newton (or CG) solver MuJoCo 4.0.1 computes the step map
``qacc = (qvel_{i+1} - qvel_i) / h`` as the minimiser of a convex quadratic in the *effective metric*
(mujoco doc ``computation/index.rst``, eq_discrete_update; ``engine_metric.c``)::

    A qacc = qfrc_smooth + efm_c + efm_ca + J_q' D_q aref_q,
    A = M + efm_fluid + diag(efm_diag) + K_efm + sum_t ts_t j_t j_t' + sum_a as_a r_a r_a' + J_q' D_q J_q

where ``M`` is the CSR ``d.M`` (lower triangle, ``m.M_rownnz/rowadr/colind``), ``K_efm`` the flex
block ``d.efm_K_*`` (h^2 K + h D of the flex, both triangles), ``efm_diag`` the joint damping and
stiffness, ``j_t`` the tendon Jacobians of the tendons with metric terms (``d.efm_tid``, scale
``d.efm_ts``: the Peck passive springs and damping), ``r_a`` the actuator moments of the actuators
with metric terms (``d.efm_aid``, scale ``d.efm_as``), the passive flex contact rows
(``d.efm_con_*``), and ``J_q, D_q`` the constraint rows (``d.efc_J``, ``d.efc_D``) in the quadratic
zone of the solution, decided from ``J qacc - aref`` (:func:`quadratic_rows`; ``d.efc_state`` can be
stale in 4.0.1: it reported the jaw's active posterior-wall limit row as satisfied).

Two ways to build it from a data that holds a finished ``mj_step2`` (or ``mj_forward``):

* :func:`effective_metric` (and :func:`metric_triplets`): the reference, plain scipy products of
  every term; ~12 ms on jaw_hyoid_tongue (nv 2502).
* :class:`MetricAssembler`: the same matrix as its lower triangle in compressed columns
  (:class:`LowerCSC`), for repeated use on one model. The sparsity pattern (M and the flex block
  are fixed per model; the rank-one terms change with the set of stretched passive muscles,
  active constraint rows and contacts) is computed once per distinct pattern and kept with the
  scatter of MuJoCo's arrays onto it, so a repeated pattern costs gathers and one ``bincount``
  (~1 ms). Equal :attr:`LowerCSC.pattern` ids mean equal patterns, which lets a factorisation
  reuse its symbolic analysis (:class:`converter.sparse.SpdSolver`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from converter.sparse import LowerCSC


def check_metric_model(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Raise ``ValueError`` unless the step of ``model`` is the effective-metric Newton/CG solve."""
    if model.opt.integrator != mujoco.mjtIntegrator.mjINT_DISCRETE or not data.efm_active:
        raise ValueError("the analytic derivative needs integrator='discrete' (use derivative = 'fd')")
    if model.opt.solver == mujoco.mjtSolver.mjSOL_PGS:
        raise ValueError("the analytic derivative needs the Newton or CG solver (use derivative = 'fd')")


def _row_gather(rownnz, rowadr, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lengths, source index) packing rows ``sel`` of one of MuJoCo's row-compressed arrays (rows
    may be stored anywhere): position k of the packed rows reads MuJoCo's entry rowadr[row] + (k -
    start of row in the packing)."""
    sel = np.asarray(sel, np.int64)
    nnz = np.asarray(rownnz, np.int64)[sel]
    off = np.zeros(len(sel) + 1, np.int64)
    np.cumsum(nnz, out=off[1:])
    return nnz, np.repeat(np.asarray(rowadr, np.int64)[sel] - off[:-1], nnz) + np.arange(off[-1], dtype=np.int64)


def csr_from_mujoco(nrow: int, ncol: int, val, rownnz, rowadr, colind):
    """A scipy CSR matrix from one of MuJoCo's row-compressed arrays (rows may be stored anywhere)."""
    from scipy import sparse

    nnz, src = _row_gather(rownnz, rowadr, np.arange(nrow))
    indptr = np.zeros(nrow + 1, np.int64)
    np.cumsum(nnz, out=indptr[1:])
    return sparse.csr_matrix((np.asarray(val)[src], np.asarray(colind)[src], indptr), shape=(nrow, ncol))


def _coo(M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = M.tocoo()
    return c.row.astype(np.int64), c.col.astype(np.int64), c.data


def quadratic_rows(model: mujoco.MjModel, data: mujoco.MjData, J=None) -> np.ndarray:
    """Indices of the constraint rows in the quadratic zone of the solution in ``data``.

    Decided from the solution itself, ``jar = J qacc - aref``: equality rows always; limits and
    frictionless or pyramidal contact rows where jar < 0 (they push); friction-loss rows where
    |jar| < R frictionloss. (``d.efc_state`` is not used: in mujoco 4.0.1 it can hold the states of
    the solver's last iterate before its final step, e.g. a jaw-limit row reported satisfied while
    it carries force.) Elliptic cones raise ``ValueError``.
    """
    m, d = model, data
    n = d.nefc
    if n == 0:
        return np.zeros(0, int)
    J = efc_jacobian(m, d) if J is None else J
    jar = J @ np.asarray(d.qacc, float) - np.asarray(d.efc_aref[:n], float)
    typ = np.asarray(d.efc_type[:n])
    C = mujoco.mjtConstraint
    if np.any(typ == int(C.mjCNSTR_CONTACT_ELLIPTIC)):
        raise ValueError("elliptic friction cones are not supported by the analytic derivative (use 'fd')")
    eq = typ == int(C.mjCNSTR_EQUALITY)
    fric = (typ == int(C.mjCNSTR_FRICTION_DOF)) | (typ == int(C.mjCNSTR_FRICTION_TENDON))
    bound = np.asarray(d.efc_R[:n], float) * np.asarray(d.efc_frictionloss[:n], float)
    active = eq | (fric & (np.abs(jar) < bound)) | (~eq & ~fric & (jar < 0))
    return np.flatnonzero(active & (np.asarray(d.efc_D[:n]) > 0))


def efc_jacobian(model: mujoco.MjModel, data: mujoco.MjData):
    """The constraint Jacobian ``d.efc_J`` as scipy CSR (nefc, nv), from the sparse or dense layout."""
    from scipy import sparse

    m, d = model, data
    if mujoco.mj_isSparse(m):
        return csr_from_mujoco(d.nefc, m.nv, d.efc_J, d.efc_J_rownnz, d.efc_J_rowadr, d.efc_J_colind)
    return sparse.csr_matrix(np.asarray(d.efc_J[: d.nefc * m.nv]).reshape(d.nefc, m.nv))


def moment_matrix(model: mujoco.MjModel, data: mujoco.MjData):
    """The actuator moments ``d.actuator_moment`` as scipy CSR (nu, nv): qfrc_actuator = R' force.

    Needs one output row per actuator (``actuator_outnum == 1``, true for joint and tendon
    transmissions); other models raise ``ValueError`` (use ``derivative = 'fd'``).
    """
    check_moment_layout(model, data)
    return csr_from_mujoco(model.nu, model.nv, data.actuator_moment, data.moment_rownnz, data.moment_rowadr,
                           data.moment_colind)


def check_moment_layout(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Raise ``ValueError`` unless ``d.actuator_moment`` has one row per actuator (see :func:`moment_matrix`)."""
    m = model
    if len(data.moment_rownnz) != m.nu or np.any(np.asarray(m.actuator_outnum) != 1) \
            or np.any(np.asarray(m.actuator_outadr) != np.arange(m.nu)):
        raise ValueError("the analytic derivative needs one moment row per actuator (use derivative = 'fd')")



def _gather_rows(sel: np.ndarray, rownnz, rowadr, colind, val) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lengths, columns, values) of the rows ``sel`` of one of MuJoCo's row-compressed arrays."""
    nnz, idx = _row_gather(rownnz, rowadr, sel)
    return nnz, np.asarray(colind)[idx].astype(np.int64), np.asarray(val, float)[idx]


@dataclass
class RankOneRows:
    """Terms s_r j_r j_r' of the metric: sparse rows j_r (concatenated) and their scales."""

    lengths: list[np.ndarray] = field(default_factory=list)
    cols: list[np.ndarray] = field(default_factory=list)
    vals: list[np.ndarray] = field(default_factory=list)
    scales: list[np.ndarray] = field(default_factory=list)

    def add(self, lengths: np.ndarray, cols: np.ndarray, vals: np.ndarray, scales: np.ndarray) -> None:
        if len(lengths):
            self.lengths.append(np.asarray(lengths, np.int64))
            self.cols.append(np.asarray(cols, np.int64))
            self.vals.append(np.asarray(vals, float))
            self.scales.append(np.asarray(scales, float))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not self.lengths:
            z = np.zeros(0, np.int64)
            return z, z, np.zeros(0), np.zeros(0)
        return (np.concatenate(self.lengths), np.concatenate(self.cols), np.concatenate(self.vals),
                np.concatenate(self.scales))


def rank_one_rows(model: mujoco.MjModel, data: mujoco.MjData, constraint_rows: np.ndarray | None = None,
                  J=None) -> RankOneRows:
    """The metric's terms s_r j_r j_r' at ``data``: the tendons and actuators with metric terms, the
    passive flex contact rows and the constraint rows in their quadratic zone (module docstring),
    decided from ``data.qacc``. With ``constraint_rows`` (that zone, given explicitly) every
    constraint row is listed, those outside the zone with scale 0: the pattern then depends only on
    the rows MuJoCo made, not on their zones. ``J``: :func:`efc_jacobian` of ``data`` if the caller
    has it."""
    m, d = model, data
    out = RankOneRows()
    if d.nefmT:
        tid = np.asarray(d.efm_tid[: d.nefmT], np.int64)
        ln, c, v = _gather_rows(tid, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind, d.ten_J)
        out.add(ln, c, v, np.asarray(d.efm_ts[: d.nefmT], float))
    if d.nefmA:
        check_moment_layout(m, d)
        aid = np.asarray(d.efm_aid[: d.nefmA], np.int64)
        ln, c, v = _gather_rows(aid, d.moment_rownnz, d.moment_rowadr, d.moment_colind, d.actuator_moment)
        out.add(ln, c, v, np.asarray(d.efm_as[: d.nefmA], float))
    if d.nefmcon:  # passive flex contact rows: [nnz, conid, colind...] / [scale, force, val...]
        ind, val = np.asarray(d.efm_con_ind), np.asarray(d.efm_con_val)
        adr = 0
        while adr < d.nefmcon:
            nnz = int(ind[adr])
            out.add(np.array([nnz]), ind[adr + 2: adr + 2 + nnz], val[adr + 2: adr + 2 + nnz],
                    np.array([float(val[adr])]))
            adr += 2 + nnz
    if d.nefc:
        J = efc_jacobian(m, d) if J is None else J
        D = np.asarray(d.efc_D[: d.nefc], float)
        if constraint_rows is None:
            keep = quadratic_rows(m, d, J)
            J, D = J[keep], D[keep]
        else:
            D = np.where(np.isin(np.arange(d.nefc), np.asarray(constraint_rows, np.int64)), D, 0.0)
        if J.shape[0]:
            J.sort_indices()  # in place; the same matrix (MuJoCo's rows are sorted already)
            out.add(np.diff(J.indptr), J.indices, J.data, D)
    return out


def metric_triplets(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, values) of every entry of the Hessian A (both triangles, duplicates to be summed).

    See :func:`effective_metric`.
    """
    from scipy import sparse

    m, d, nv = model, data, model.nv
    check_metric_model(m, d)
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def lower_sym(val) -> None:  # a symmetric matrix stored as M's lower triangle
        L = csr_from_mujoco(nv, nv, val, m.M_rownnz, m.M_rowadr, m.M_colind).tocoo()
        off = L.row != L.col
        parts.append((np.concatenate([L.row, L.col[off]]).astype(np.int64),
                      np.concatenate([L.col, L.row[off]]).astype(np.int64),
                      np.concatenate([L.data, L.data[off]])))

    lower_sym(d.M)
    if d.efm_fluid is not None and len(d.efm_fluid) and np.any(d.efm_fluid):
        lower_sym(d.efm_fluid)
    if d.efm_diag is not None and len(d.efm_diag):
        ar = np.arange(nv, dtype=np.int64)
        parts.append((ar, ar, np.asarray(d.efm_diag, float).copy()))
    if d.nefmK:
        parts.append(_coo(csr_from_mujoco(nv, nv, d.efm_K_val, d.efm_K_rownnz, d.efm_K_rowadr, d.efm_K_colind)))
    lengths, cols, vals, scales = rank_one_rows(m, d).arrays()
    if len(lengths):  # sum_r s_r j_r j_r' as one sparse product R' diag(s) R
        indptr = np.zeros(len(lengths) + 1, np.int64)
        np.cumsum(lengths, out=indptr[1:])
        R = sparse.csr_matrix((vals, cols, indptr), shape=(len(lengths), nv))
        parts.append(_coo(R.T @ sparse.diags(scales) @ R))
    rows, cols, vals = (np.concatenate(x) for x in zip(*parts))
    return rows, cols, vals


def effective_metric(model: mujoco.MjModel, data: mujoco.MjData):
    """The Hessian A of the discrete step (module docstring) at ``data``, as scipy CSC (nv, nv).

    ``data`` must hold a finished ``mj_step2`` (or ``mj_forward``) under ``integrator="discrete"``:
    the metric terms, the constraint rows and the solution ``qacc`` that decides their zones.
    """
    from scipy import sparse

    r, c, v = metric_triplets(model, data)
    return sparse.csc_matrix((v, (r, c)), shape=(model.nv, model.nv))


def _lower_pairs(lengths: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For rank-one rows (concatenated): (row, position i, position k) of every entry j_i j_k with
    col_i >= col_k, i.e. each row's outer product restricted to the lower triangle."""
    sq = lengths * lengths
    row = np.repeat(np.arange(len(lengths), dtype=np.int64), sq)
    start = np.zeros(len(lengths) + 1, np.int64)
    np.cumsum(lengths, out=start[1:])
    pstart = np.zeros(len(lengths) + 1, np.int64)
    np.cumsum(sq, out=pstart[1:])
    k = np.arange(pstart[-1], dtype=np.int64) - pstart[row]
    a = start[row] + k // lengths[row]
    b = start[row] + k % lengths[row]
    keep = cols[a] >= cols[b]
    return row[keep], a[keep], b[keep]


class _FlexStructure(NamedTuple):
    """MuJoCo's CSR structure of the flex block and its lower entries (rows, cols, gather index)."""

    rownnz: np.ndarray
    rowadr: np.ndarray
    colind: np.ndarray  # the used part of efm_K_colind
    lower: tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass
class _Pattern:
    """One sparsity pattern of the metric and the scatter of the raw entries onto it."""

    pattern: int
    colptr: np.ndarray
    rowind: np.ndarray
    target: np.ndarray  # output position of each raw entry (fixed entries, then rank-one pairs)
    pair_row: np.ndarray
    pair_a: np.ndarray
    pair_b: np.ndarray


@dataclass
class MetricAssembler:
    """The effective metric of repeated steps of one model, as :class:`LowerCSC` (module docstring).

    Args:
        model: the compiled model (``integrator="discrete"``, Newton or CG).
        max_patterns: how many distinct sparsity patterns to keep (least recently used dropped).
    """

    model: mujoco.MjModel
    max_patterns: int = 16
    hits: int = field(default=0, init=False)
    misses: int = field(default=0, init=False)
    _patterns: OrderedDict = field(default_factory=OrderedDict, init=False, repr=False)
    _pattern_ids: dict = field(default_factory=dict, init=False, repr=False)
    _fixed: tuple | None = field(default=None, init=False, repr=False)
    _k_struct: _FlexStructure | None = field(default=None, init=False, repr=False)
    _k_version: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        m = self.model
        nnz, self._m_idx = _row_gather(m.M_rownnz, m.M_rowadr, np.arange(m.nv))
        self._m_rows = np.repeat(np.arange(m.nv, dtype=np.int64), nnz)
        self._m_cols = np.asarray(m.M_colind, np.int64)[self._m_idx]

    def _flex_block(self, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, gather index into ``d.efm_K_val``) of the flex block's lower entries, kept
        while MuJoCo's CSR structure of the block (``efm_K_rownnz/rowadr/colind``) is unchanged."""
        nv = self.model.nv
        rownnz, rowadr = np.asarray(d.efm_K_rownnz[:nv]), np.asarray(d.efm_K_rowadr[:nv])
        held = self._k_struct
        if held is not None and np.array_equal(rownnz, held.rownnz) and np.array_equal(rowadr, held.rowadr) \
                and np.array_equal(np.asarray(d.efm_K_colind[: len(held.colind)]), held.colind):
            return held.lower
        nnz, idx = _row_gather(rownnz, rowadr, np.arange(nv))
        rows = np.repeat(np.arange(nv, dtype=np.int64), nnz)
        cols = np.asarray(d.efm_K_colind, np.int64)[idx]
        low = rows >= cols
        used = int(idx.max()) + 1 if len(idx) else 0
        self._k_struct = _FlexStructure(rownnz.copy(), rowadr.copy(), np.asarray(d.efm_K_colind[:used]).copy(),
                                        (rows[low], cols[low], idx[low]))
        self._k_version += 1
        return self._k_struct.lower

    def assemble(self, data: mujoco.MjData, constraint_rows: np.ndarray | None = None, J=None) -> LowerCSC:
        """The metric at ``data`` (a finished ``mj_step2`` or ``mj_forward``; or any data whose
        constraint stage has run, with the quadratic zone given as ``constraint_rows``); ``J``: its
        constraint Jacobian if the caller has it (:func:`efc_jacobian`)."""
        m, d, nv = self.model, data, self.model.nv
        check_metric_model(m, d)
        k_rows, k_cols, k_idx = self._flex_block(d) if d.nefmK else (np.zeros(0, np.int64),) * 3
        lengths, cols, vals, scales = rank_one_rows(m, d, constraint_rows, J).arrays()
        key = (self._k_version if d.nefmK else -1, lengths.tobytes(), cols.tobytes())
        entry = self._patterns.get(key)
        if entry is None:
            entry = self._new_pattern(key, k_rows, k_cols, lengths, cols)
            self.misses += 1
        else:
            self._patterns.move_to_end(key)
            self.hits += 1
        Mv = np.asarray(d.M, float)[self._m_idx]
        fluid = np.asarray(d.efm_fluid, float) if d.efm_fluid is not None else np.zeros(0)
        if len(fluid):
            Mv = Mv + fluid[self._m_idx]
        diag = np.asarray(d.efm_diag, float)[:nv] if d.efm_diag is not None and len(d.efm_diag) else np.zeros(nv)
        raw = np.concatenate([Mv, diag, np.asarray(d.efm_K_val, float)[k_idx] if len(k_idx) else np.zeros(0),
                              scales[entry.pair_row] * vals[entry.pair_a] * vals[entry.pair_b]])
        values = np.bincount(entry.target, weights=raw, minlength=len(entry.rowind))
        return LowerCSC(nv, entry.colptr, entry.rowind, values, entry.pattern)

    def _fixed_pattern(self, key: int, k_rows: np.ndarray, k_cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sorted linear indices col * nv + row, target of each fixed raw entry) of M + diag + K;
        ``key`` names the flex block's structure (-1: none)."""
        if self._fixed is None or self._fixed[0] != key:
            nv = self.model.nv
            diag = np.arange(nv, dtype=np.int64)
            rows = np.concatenate([self._m_rows, diag, k_rows])
            cs = np.concatenate([self._m_cols, diag, k_cols])
            lin, target = np.unique(cs * nv + rows, return_inverse=True)
            self._fixed = (key, lin, target.ravel().astype(np.int64))
        return self._fixed[1], self._fixed[2]

    def _new_pattern(self, key: tuple, k_rows: np.ndarray, k_cols: np.ndarray, lengths: np.ndarray,
                     cols: np.ndarray) -> _Pattern:
        """Scatter for a new rank-one layout: the fixed pattern plus the pairs that fall outside it."""
        nv = self.model.nv
        lin_f, target_f = self._fixed_pattern(key[0], k_rows, k_cols)
        pr, pa, pb = _lower_pairs(lengths, cols)
        lin_p = cols[pb] * nv + cols[pa]  # column-major position of (row cols[pa] >= col cols[pb])
        pos = np.searchsorted(lin_f, lin_p)
        inside = (pos < len(lin_f)) & (lin_f[np.minimum(pos, len(lin_f) - 1)] == lin_p)
        new = np.unique(lin_p[~inside])
        if len(new):
            lin = np.insert(lin_f, np.searchsorted(lin_f, new), new)
            target_f = target_f + np.searchsorted(new, lin_f)[target_f]
            pos = np.searchsorted(lin, lin_p)
        else:
            lin = lin_f
        pattern_key = (key[0], new.tobytes())
        pid = self._pattern_ids.get(pattern_key)
        if pid is None:
            pid = self._pattern_ids[pattern_key] = len(self._pattern_ids)
        colptr = np.zeros(nv + 1, np.int64)
        np.cumsum(np.bincount(lin // nv, minlength=nv), out=colptr[1:])
        entry = _Pattern(pid, colptr, lin % nv, np.concatenate([target_f, pos]), pr, pa, pb)
        self._patterns[key] = entry
        while len(self._patterns) > self.max_patterns:
            self._patterns.popitem(last=False)
        return entry
