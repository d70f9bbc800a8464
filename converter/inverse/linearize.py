"""The affine map from controls to next-step marker velocities (thesis eq. 2.11), from MuJoCo itself.

Notation (SI): ``a`` are the QP's controls (muscle or exciter-group activations, in [0, 1]); the
actuator controls are ``ctrl = clip(E a, 0, 1)`` with the (nu, nc) control matrix ``E`` of a
:class:`~converter.inverse.controls.ControlMap`. The *next-step marker velocity* is

    v_{i+1}(a) = J(q_i) qvel_{i+1}(a)          (3 nm,) in m/s

with ``J`` the site Jacobians at the current configuration, so the marker positions after the step
are x_{i+1} = x_i + h v_{i+1} to first order (exactly for sites on flex vertex bodies, which move on
world-axis slides). The map is written as ``v(a) = v0 + H (a - a0)`` around a linearisation point
``a0`` (:class:`AffineMap`), with ``H = J B`` and ``B = d qvel_{i+1} / d a`` (nv, nc).

Both linearizers take the base point from the real MuJoCo step: ``mj_step1`` once on the caller's
data, then ``mj_step2`` on a scratch copy with ``ctrl = E a0``, so ``v0 = J qvel_{i+1}(a0)`` is exact
(it carries gravity, elasticity, contacts and the previous activations). They differ in ``B``.

:class:`AnalyticLinearizer` (default): one sparse factorisation
------------------------------------------------------------------
Under ``integrator="discrete"`` with the Newton (or CG) solver MuJoCo 4.0.1 computes the step map
``qacc = (qvel_{i+1} - qvel_i) / h`` as the minimiser of a convex quadratic in the *effective metric*
(mujoco doc ``computation/index.rst``, eq_discrete_update; ``engine_metric.c``)::

    A qacc = qfrc_smooth + efm_c + efm_ca + J_q' D_q aref_q,
    A = M + efm_fluid + diag(efm_diag) + K_efm + sum_t ts_t j_t j_t' + sum_a as_a r_a r_a' + J_q' D_q J_q

where ``M`` is the CSR ``d.M`` (lower triangle, ``m.M_rownnz/rowadr/colind``), ``K_efm`` the flex
block ``d.efm_K_*`` (h^2 K + h D of the flex, both triangles), ``efm_diag`` the joint damping and
stiffness, ``j_t`` the tendon Jacobians of the tendons with metric terms (``d.efm_tid``, scale
``d.efm_ts``: the Peck passive springs and damping), ``r_a`` the actuator moments of the actuators
with metric terms (``d.efm_aid``, scale ``d.efm_as``), and ``J_q, D_q`` the constraint rows
(``d.efc_J``, ``d.efc_D``) in the quadratic zone of the solution, decided from ``J qacc - aref``
(:func:`quadratic_rows`; ``d.efc_state`` can be stale in 4.0.1: it reported the jaw's active
posterior-wall limit row as satisfied). With the active set fixed this is linear, so
(:func:`joint_space_map`)::

    B = h A^-1 R' diag(g) E,   R = d.actuator_moment (nu, nv),  g_k = d force_k / d ctrl_k (+ metric terms)

assembled with scipy from the scratch data (which holds every term at q_i and the solution at a0)
and solved with one sparse Cholesky factorisation (CHOLMOD through the optional ``cvxopt``) or,
without it, SuperLU (``scipy.sparse.linalg.splu``, minimum degree on A'+A, no pivoting: A is
symmetric positive definite), one solve per control column (:func:`solve_spd`). ``h A^-1`` is
checked against the step's response to ``qfrc_applied`` in ``tests/inverse/test_analytic.py``.

* Fixed-gain actuators (the constant-force tongue fibres, ``gaintype="fixed"``): ``g_k = gainprm_0``
  and no metric term, so ``qvel_{i+1}`` is affine in ctrl and ``B`` is exact for *any* a that keeps
  the constraint active set (measured: 2e-9 relative to a real step for random activations on the
  synthetic flex, 3e-14..6e-14 on the full tongue; the tongue columns equal finite differences to
  4e-12).
* Peck muscles (``gaintype="muscle"``): MuJoCo folds the muscle's length and velocity stiffness,
  clamped to the stabilising sign, ``gp = max(0, -u dgain/dl)``, ``gv = max(0, -u dgain/dv)``, into
  the metric (``as = h^2 gp + h gv``) and shifts the force by ``efm_ca = -h gp (r.qvel_i) r``. Both
  grow with u, so ``qvel_{i+1}`` is a *rational* function of u: strongly concave near u = 0, where
  the metric term soon dominates the effective inertia along the muscle's line (bi_mt at rest: the
  tangent at 0 overestimates the response to u = 0.001 / 0.01 / 0.1 by 3.4x / 14x / 25x).
  Differentiating ``A qacc = rhs`` at a0 gives the tangent column
  ``g_k = gain_k - h c_p,k (r_k.qvel_{i+1}) - h c_v,k (r_k.qacc)`` with ``c_p = max(0, -dgain/dl)``,
  ``c_v = max(0, -dgain/dv)`` (``mju_muscleGain`` differenced in length and velocity; ``u c_p``
  equals MuJoCo's ``d.efm_ak / h`` to 1e-5). Against centred finite differences it is within
  5e-4 .. 7e-3 (Frobenius; worst column 2.5e-2): MuJoCo also scales each constraint row's impedance
  by the metric's diagonal, which these ctrl-dependent terms change, and that is not differentiated.
  The map is exact only *at* a0, so the tracker re-linearises every step around the previous
  activations (``relinearize`` adds passes around the QP solution).
* Contacts and joint limits (bite stops, the TMJ wall) make the map piecewise affine: a step whose
  active set differs from the one at a0 is mispredicted (the tracker records this per step as
  ``prediction_error``). The base point ``v0`` is always exact.
* Reuse (``reuse = k``): ``B`` is refactored every k-th linearisation and reused in between with the
  current ``J`` and the current exact base point; the metric changes slowly, so this trades a small
  error in the *slope* for speed (the position feedback removes what it leaves; measured in
  ``benchmarks/inverse.py``).

Cost on jaw_hyoid_tongue (nv 2502; 22 controls) on the 2-core box (load < 1): base point
(``mj_copyData`` + ``mj_step2``) 15-21 ms, assembly 9-13 ms, factor 4.5-6 ms (CHOLMOD; its symbolic
analysis is reused while the metric's pattern, i.e. the set of active constraint rows, is unchanged:
:class:`SymbolicCache`) or 17-45 ms (SuperLU), 22 solves 5-7 ms (CHOLMOD) or 8-35 ms (SuperLU); the
finite differences below take 0.35-0.5 s for the same map (``benchmarks/inverse.py --compare``).

:class:`FiniteDifferenceLinearizer` (``derivative = "fd"``)
-----------------------------------------------------------
For the base point and each control column a copy of the data runs ``mj_step2`` with
``ctrl = E (a0 + delta e_j)``: ``B[:, j] = (qvel_next(a0 + delta e_j) - qvel_next(a0)) / delta``
(a secant; ``delta`` is moved to the other side of ``a0_j`` where ``a0_j + delta > 1`` so no control
is clamped). It needs no knowledge of MuJoCo's internals (any integrator, any actuator), but costs
(nc + 1) ``mj_step2`` per linearisation: each ~18-35 ms (``mj_copyData`` 0.8 ms + ``mj_step2``)
on jaw_hyoid_tongue. A secant of a Peck column underestimates the response near u = 0 (the 0.05
secant: the response to u = 0.001 by 7x), which made the jaw closers oscillate in the /a/ settle phase
(``scenarios/inverse_a.toml``). Measured on jaw_hyoid (14 bilateral Peck controls, jaw open at
a0 = 0.15 on the openers): the error of the predicted change relative to the change is 0.33 / 0.034 /
0.0032 for |a - a0| = 0.1 / 0.01 / 0.001.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import mujoco
import numpy as np

from converter.inverse.controls import ControlMap


@dataclass
class AffineMap:
    """v(a) = v0 + H (a - a0): next-step marker velocities (3 nm,) in m/s for controls a (nc,)."""

    a0: np.ndarray
    v0: np.ndarray
    H: np.ndarray
    qvel0: np.ndarray | None = None  # next-step joint velocities at a0 (nv,)
    B: np.ndarray | None = None  # d qvel_next / d a (nv, nc)

    def predict(self, a: np.ndarray) -> np.ndarray:
        """Predicted next-step marker velocities (m/s) for controls ``a``."""
        return self.v0 + self.H @ (np.asarray(a, float) - self.a0)

    def predict_qvel(self, a: np.ndarray) -> np.ndarray:
        """Predicted next-step joint velocities for controls ``a`` (needs ``B``)."""
        if self.B is None or self.qvel0 is None:
            raise ValueError("this map was built without joint-space columns")
        return self.qvel0 + self.B @ (np.asarray(a, float) - self.a0)


def site_jacobian(model: mujoco.MjModel, data: mujoco.MjData, site_ids: np.ndarray) -> np.ndarray:
    """(3 nm, nv) translational Jacobians of the sites at the data's current kinematics."""
    J = np.zeros((3 * len(site_ids), model.nv))
    for k, s in enumerate(site_ids):
        mujoco.mj_jacSite(model, data, J[3 * k: 3 * k + 3], None, int(s))
    return J


@dataclass
class LinearizeTiming:
    """Wall-clock seconds spent in the last :meth:`FiniteDifferenceLinearizer.linearize` call."""

    step1_s: float = 0.0
    columns_s: float = 0.0
    n_columns: int = 0


@dataclass
class FiniteDifferenceLinearizer:
    """Secant finite differences of the real MuJoCo step along each control column (module docstring).

    Args:
        model: the compiled model.
        site_ids: the marker sites, in order.
        controls: the control map (``E``).
        delta: secant step in activation units (the map is affine for fixed-gain actuators, so any
            value works there; for Peck muscles a small one, 1e-3 to 1e-2, gives the tangent).
        threads: worker threads for the columns (MuJoCo releases the GIL inside ``mj_step2``).
    """

    model: mujoco.MjModel
    site_ids: np.ndarray
    controls: ControlMap
    delta: float = 1e-3
    threads: int = 1
    timing: LinearizeTiming = field(default_factory=LinearizeTiming)
    last_jacobian: np.ndarray | None = field(default=None, init=False, repr=False)
    _scratch: list = field(default_factory=list, init=False, repr=False)
    _pool: ThreadPoolExecutor | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0 < self.delta <= 0.5:
            raise ValueError(f"delta {self.delta} must be in (0, 0.5]")
        self.site_ids = np.asarray(self.site_ids, int)
        n = max(1, int(self.threads))
        self._scratch = [mujoco.MjData(self.model) for _ in range(n)]
        if n > 1:
            self._pool = ThreadPoolExecutor(max_workers=n)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _next_qvel(self, scratch: mujoco.MjData, data: mujoco.MjData, a: np.ndarray) -> np.ndarray:
        mujoco.mj_copyData(scratch, self.model, data)
        scratch.ctrl[:] = self.controls.ctrl(a)
        mujoco.mj_step2(self.model, scratch)
        return scratch.qvel.copy()

    def linearize(self, data: mujoco.MjData, a0: np.ndarray, *, step1_done: bool = False,
                  refresh: bool = True) -> AffineMap:
        """The affine map around ``a0`` at the state of ``data`` (``refresh`` is accepted for
        interface parity with :class:`AnalyticLinearizer`: every call differences afresh).

        ``data`` must be at the start of a step. Unless ``step1_done``, ``mj_step1`` is run on it (so
        its kinematics, site positions and Jacobians are those of the current state and the caller
        finishes the step with ``mj_step2``). ``data`` is not advanced.
        """
        m = self.model
        a0 = np.clip(np.asarray(a0, float), 0.0, 1.0)
        t0 = time.perf_counter()
        if not step1_done:
            mujoco.mj_step1(m, data)
        J = site_jacobian(m, data, self.site_ids)
        self.last_jacobian = J
        t1 = time.perf_counter()
        nc = self.controls.n
        steps = np.where(a0 + self.delta <= 1.0, self.delta, -self.delta)
        points = [a0] + [a0 + steps[j] * np.eye(nc)[j] for j in range(nc)]
        if self._pool is None:
            q = [self._next_qvel(self._scratch[0], data, p) for p in points]
        else:
            n = len(self._scratch)
            chunks = [list(range(k, len(points), n)) for k in range(n)]

            def run(k: int) -> list[tuple[int, np.ndarray]]:
                return [(i, self._next_qvel(self._scratch[k], data, points[i])) for i in chunks[k]]

            q = [None] * len(points)
            for part in self._pool.map(run, range(n)):
                for i, v in part:
                    q[i] = v
        qvel0 = q[0]
        B = np.column_stack([(q[j + 1] - qvel0) / steps[j] for j in range(nc)]) if nc else np.zeros((m.nv, 0))
        self.timing = LinearizeTiming(t1 - t0, time.perf_counter() - t1, len(points))
        return AffineMap(a0=a0, v0=J @ qvel0, H=J @ B, qvel0=qvel0, B=B)


# ---------------------------------------------------------------------------------------------
# Analytic map from MuJoCo's effective metric (module docstring)

def csr_from_mujoco(nrow: int, ncol: int, val, rownnz, rowadr, colind):
    """A scipy CSR matrix from one of MuJoCo's row-compressed arrays (rows may be stored anywhere)."""
    from scipy import sparse

    rownnz = np.asarray(rownnz[:nrow], np.int64)
    rowadr = np.asarray(rowadr[:nrow], np.int64)
    total = int(rownnz.sum())
    indptr = np.zeros(nrow + 1, np.int64)
    np.cumsum(rownnz, out=indptr[1:])
    # position k of the packed result reads MuJoCo's entry rowadr[row] + (k - indptr[row])
    src = np.repeat(rowadr - indptr[:-1], rownnz) + np.arange(total, dtype=np.int64)
    return sparse.csr_matrix((np.asarray(val)[src], np.asarray(colind)[src], indptr), shape=(nrow, ncol))


def _coo(M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = M.tocoo()
    return c.row.astype(np.int64), c.col.astype(np.int64), c.data


def metric_triplets(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, values) of every entry of the Hessian A (both triangles, duplicates to be summed).

    See :func:`effective_metric`.
    """
    from scipy import sparse

    m, d, nv = model, data, model.nv
    if m.opt.integrator != mujoco.mjtIntegrator.mjINT_DISCRETE or not d.efm_active:
        raise ValueError("the analytic derivative needs integrator='discrete' (use derivative = 'fd')")
    if m.opt.solver == mujoco.mjtSolver.mjSOL_PGS:
        raise ValueError("the analytic derivative needs the Newton or CG solver (use derivative = 'fd')")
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
    if d.nefmT:
        tid = np.asarray(d.efm_tid[: d.nefmT])
        s = np.asarray(d.efm_ts[: d.nefmT], float)
        TJ = csr_from_mujoco(m.ntendon, nv, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)[tid]
        parts.append(_coo(TJ.T @ sparse.diags(s) @ TJ))
    if d.nefmA:
        aid = np.asarray(d.efm_aid[: d.nefmA])
        s = np.asarray(d.efm_as[: d.nefmA], float)
        Ra = moment_matrix(m, d)[aid]
        parts.append(_coo(Ra.T @ sparse.diags(s) @ Ra))
    if d.nefmcon:  # passive flex contact rows: [nnz, conid, colind...] / [scale, force, val...]
        ind, val = np.asarray(d.efm_con_ind), np.asarray(d.efm_con_val)
        adr = 0
        while adr < d.nefmcon:
            nnz = int(ind[adr])
            cols = ind[adr + 2: adr + 2 + nnz].astype(np.int64)
            row = val[adr + 2: adr + 2 + nnz]
            parts.append((np.repeat(cols, nnz), np.tile(cols, nnz), float(val[adr]) * np.outer(row, row).ravel()))
            adr += 2 + nnz
    if d.nefc:
        J = efc_jacobian(m, d)
        keep = quadratic_rows(m, d, J)
        if len(keep):
            Jq = J[keep]
            parts.append(_coo(Jq.T @ sparse.diags(np.asarray(d.efc_D[: d.nefc], float)[keep]) @ Jq))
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
    m = model
    if len(data.moment_rownnz) != m.nu or np.any(np.asarray(m.actuator_outnum) != 1) \
            or np.any(np.asarray(m.actuator_outadr) != np.arange(m.nu)):
        raise ValueError("the analytic derivative needs one moment row per actuator (use derivative = 'fd')")
    return csr_from_mujoco(model.nu, model.nv, data.actuator_moment, data.moment_rownnz, data.moment_rowadr,
                           data.moment_colind)


def _gain_and_slopes(model: mujoco.MjModel, data: mujoco.MjData, k: int) -> tuple[float, float, float]:
    """(gain, d gain / d length, d gain / d velocity) of actuator k at the data's state."""
    m, d = model, data
    gt = int(m.actuator_gaintype[k])
    prm = np.asarray(m.actuator_gainprm[k], float)
    if gt == mujoco.mjtGain.mjGAIN_FIXED:
        return float(prm[0]), 0.0, 0.0
    L, V = float(d.actuator_length[k]), float(d.actuator_velocity[k])
    if gt == mujoco.mjtGain.mjGAIN_AFFINE:
        return float(prm[0] + prm[1] * L + prm[2] * V), float(prm[1]), float(prm[2])
    if gt == mujoco.mjtGain.mjGAIN_MUSCLE:
        lr = np.asarray(m.actuator_lengthrange[k], float).copy()
        acc0 = float(m.actuator_acc0[k])
        p9 = prm[:9].copy()

        def g(length: float, vel: float) -> float:
            return mujoco.mju_muscleGain(length, vel, lr, acc0, p9)

        el = 1e-7 * max(abs(lr[1] - lr[0]), 1e-6)
        ev = 1e-6 * max(abs(float(prm[6])) * abs(lr[1] - lr[0]), 1e-6)
        return g(L, V), (g(L + el, V) - g(L - el, V)) / (2 * el), (g(L, V + ev) - g(L, V - ev)) / (2 * ev)
    raise ValueError(f"actuator {k}: gain type {gt} is not supported by the analytic derivative (use 'fd')")


def _bias_slopes(model: mujoco.MjModel, data: mujoco.MjData, k: int) -> tuple[float, float]:
    """(d bias / d length, d bias / d velocity) of actuator k (affine bias; muscle bias unsupported)."""
    bt = int(model.actuator_biastype[k])
    if bt == mujoco.mjtBias.mjBIAS_NONE:
        return 0.0, 0.0
    if bt == mujoco.mjtBias.mjBIAS_AFFINE:
        prm = model.actuator_biasprm[k]
        return float(prm[1]), float(prm[2])
    raise ValueError(f"actuator {k}: bias type {bt} is not supported by the analytic derivative (use 'fd')")


def actuator_tangent_gains(model: mujoco.MjModel, data: mujoco.MjData, actuators: np.ndarray) -> np.ndarray:
    """(nu,) d(effective actuator force)/d ctrl of the discrete step at the data's ctrl (docstring).

    For each listed actuator: its gain, minus the ctrl-derivative of the metric terms MuJoCo adds
    for length/velocity-dependent gains (``-h c_p (r.qvel_next) - h c_v (r.qacc)``). ``data`` holds a
    finished ``mj_step2``: ``qvel`` is the next velocity, ``qacc`` the step map, ``actuator_length``,
    ``actuator_velocity`` and ``ctrl`` those of the start of the step. Other entries are 0.
    """
    m, d = model, data
    h = float(m.opt.timestep)
    acts = np.asarray(actuators, int)
    out = np.zeros(m.nu)
    # (int(...) of the enums: numpy compares an array with a pybind11 enum element by element in Python)
    if np.any(np.asarray(m.actuator_dyntype)[acts] != int(mujoco.mjtDyn.mjDYN_NONE)):
        raise ValueError("the analytic derivative needs actuators without activation dynamics (use 'fd')")
    gt = np.asarray(m.actuator_gaintype)[acts]
    fixed = acts[gt == int(mujoco.mjtGain.mjGAIN_FIXED)]
    out[fixed] = np.asarray(m.actuator_gainprm)[fixed, 0]
    other = acts[gt != int(mujoco.mjtGain.mjGAIN_FIXED)]
    vel_next = acc_map = None
    for k in other:
        gain, dgl, dgv = _gain_and_slopes(m, d, int(k))
        u = float(d.ctrl[k])
        col = gain
        if dgl or dgv:
            dbl, dbv = _bias_slopes(m, d, int(k))
            if vel_next is None:
                R = moment_matrix(m, d)
                vel_next, acc_map = R @ d.qvel, R @ d.qacc
            # gp = max(0, -(u dgl + dbl)) and gv = max(0, -(u dgv + dbv)): slopes -dgl, -dgv where active
            # (at the kink, the slope towards larger u)
            cp = -dgl if (-(u * dgl + dbl) > 0 or (-(u * dgl + dbl) == 0 and -dgl > 0)) else 0.0
            cv = -dgv if (-(u * dgv + dbv) > 0 or (-(u * dgv + dbv) == 0 and -dgv > 0)) else 0.0
            col = gain - h * cp * float(vel_next[k]) - h * cv * float(acc_map[k])
        out[k] = col
    limited = acts[np.asarray(m.actuator_forcelimited)[acts] == 1]
    for k in limited:  # a clamped force does not respond
        lo, hi = m.actuator_forcerange[k]
        if not lo < float(d.actuator_force[k]) < hi:
            out[k] = 0.0
    return out


FACTOR_BACKENDS = ("auto", "cholmod", "splu")


def cholmod_available() -> bool:
    """Whether CHOLMOD (through ``cvxopt``, an optional dependency) can be used."""
    try:
        import cvxopt.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class SymbolicCache:
    """CHOLMOD's symbolic analysis (ordering and elimination tree) of the last sparsity pattern.

    The metric's pattern changes only with the constraint rows in their quadratic zone, so most
    refreshes reuse it and pay for the numeric factorisation alone."""

    pattern: tuple[bytes, bytes] | None = None
    factor: object = None
    reused: int = 0


def solve_spd(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, n: int, rhs: np.ndarray,
              backend: str = "auto", timing: AnalyticTiming | None = None,
              symbolic: SymbolicCache | None = None) -> np.ndarray:
    """X = A^-1 rhs for the symmetric positive definite A given as triplets (duplicates summed).

    ``backend``: ``"cholmod"`` (supernodal Cholesky of ``cvxopt.cholmod``; ~5x faster here),
    ``"splu"`` (scipy's SuperLU, minimum degree on A'+A, no pivoting), or ``"auto"`` (CHOLMOD when
    cvxopt is installed, else SuperLU). ``symbolic``: reuse CHOLMOD's analysis while the pattern of
    A is unchanged.
    """
    if backend not in FACTOR_BACKENDS:
        raise ValueError(f"factorisation backend must be one of {FACTOR_BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = "cholmod" if cholmod_available() else "splu"
    t0 = time.perf_counter()
    rhs = np.asarray(rhs, float)
    if backend == "cholmod":
        import cvxopt
        import cvxopt.cholmod as chm

        low = rows >= cols  # CHOLMOD reads the lower triangle
        A = cvxopt.spmatrix(np.ascontiguousarray(vals[low], float), np.ascontiguousarray(rows[low], np.int64),
                            np.ascontiguousarray(cols[low], np.int64), (n, n))
        t1 = time.perf_counter()
        if symbolic is not None:
            colptr, rowind, _ = A.CCS
            key = (np.array(colptr).tobytes(), np.array(rowind).tobytes())
            if symbolic.pattern != key:
                symbolic.pattern, symbolic.factor = key, chm.symbolic(A, uplo="L")
            else:
                symbolic.reused += 1
            F = symbolic.factor
        else:
            F = chm.symbolic(A, uplo="L")
        chm.numeric(A, F)
        t2 = time.perf_counter()
        X = cvxopt.matrix(np.asfortranarray(rhs))
        chm.solve(F, X)
        X = np.array(X)
    else:
        from scipy import sparse

        from converter.sparse import factor_spd

        A = sparse.csc_matrix((vals, (rows, cols)), shape=(n, n))
        t1 = time.perf_counter()
        lu = factor_spd(A)
        t2 = time.perf_counter()
        # column by column: SuperLU's multi-column solve is ~3x slower than this loop here
        X = np.column_stack([lu.solve(np.ascontiguousarray(rhs[:, j])) for j in range(rhs.shape[1])]) \
            if rhs.ndim == 2 else lu.solve(rhs)
    if timing is not None:
        timing.assemble_s += t1 - t0
        timing.factor_s += t2 - t1
        timing.solve_s += time.perf_counter() - t2
    return X


@dataclass
class AnalyticTiming:
    """Wall-clock seconds of the last :meth:`AnalyticLinearizer.linearize` call."""

    step1_s: float = 0.0
    base_s: float = 0.0  # mj_copyData + mj_step2 at a0 on the scratch
    assemble_s: float = 0.0
    factor_s: float = 0.0
    solve_s: float = 0.0
    refreshed: bool = False


def joint_space_map(model: mujoco.MjModel, data: mujoco.MjData, E: np.ndarray, backend: str = "auto",
                    timing: AnalyticTiming | None = None, symbolic: SymbolicCache | None = None) -> np.ndarray:
    """B = d qvel_{i+1} / d a (nv, nc) at a finished step in ``data`` (module docstring)."""
    m = model
    tic = time.perf_counter()
    acts = np.flatnonzero(np.any(E != 0, axis=1))
    g = actuator_tangent_gains(m, data, acts)
    rhs = moment_matrix(m, data).T @ (g[:, None] * E)
    rows, cols, vals = metric_triplets(m, data)
    if timing is not None:
        timing.assemble_s += time.perf_counter() - tic
    return float(m.opt.timestep) * solve_spd(rows, cols, vals, m.nv, rhs, backend, timing, symbolic)


@dataclass
class AnalyticLinearizer:
    """Exact base point from a scratch ``mj_step2`` plus the analytic ``B`` (module docstring).

    Args:
        model: the compiled model (``integrator="discrete"``, Newton or CG).
        site_ids: the marker sites, in order.
        controls: the control map (``E``).
        reuse: refactor ``B`` every ``reuse``-th linearisation (1 = every call); in between the last
            ``B`` is used with the current site Jacobians and the current exact base point.
        backend: sparse factorisation, see :func:`solve_spd`.
    """

    model: mujoco.MjModel
    site_ids: np.ndarray
    controls: ControlMap
    reuse: int = 1
    backend: str = "auto"
    timing: AnalyticTiming = field(default_factory=AnalyticTiming)
    last_jacobian: np.ndarray | None = field(default=None, init=False, repr=False)
    _scratch: mujoco.MjData | None = field(default=None, init=False, repr=False)
    _B: np.ndarray | None = field(default=None, init=False, repr=False)
    _age: int = field(default=0, init=False, repr=False)
    _symbolic: SymbolicCache = field(default_factory=SymbolicCache, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.reuse < 1:
            raise ValueError("reuse must be >= 1")
        if self.backend not in FACTOR_BACKENDS:
            raise ValueError(f"backend must be one of {FACTOR_BACKENDS}")
        self.site_ids = np.asarray(self.site_ids, int)
        self._scratch = mujoco.MjData(self.model)
        # fail early on models the analytic route does not cover
        acts = np.flatnonzero(np.any(self.controls.E != 0, axis=1))
        if np.any(np.asarray(self.model.actuator_dyntype)[acts] != int(mujoco.mjtDyn.mjDYN_NONE)):
            raise ValueError("the analytic derivative needs actuators without activation dynamics (use 'fd')")
        if self.model.opt.integrator != mujoco.mjtIntegrator.mjINT_DISCRETE:
            raise ValueError("the analytic derivative needs integrator='discrete' (use derivative = 'fd')")

    def close(self) -> None:
        pass

    def invalidate(self) -> None:
        """Force a fresh ``B`` at the next linearisation."""
        self._B = None

    def linearize(self, data: mujoco.MjData, a0: np.ndarray, *, step1_done: bool = False,
                  refresh: bool = False) -> AffineMap:
        """The affine map around ``a0`` at the state of ``data`` (runs ``mj_step1`` unless ``step1_done``;
        ``data`` is not advanced: the caller finishes the step with ``mj_step2``)."""
        m = self.model
        a0 = np.clip(np.asarray(a0, float), 0.0, 1.0)
        t = AnalyticTiming()
        tic = time.perf_counter()
        if not step1_done:
            mujoco.mj_step1(m, data)
        J = site_jacobian(m, data, self.site_ids)
        self.last_jacobian = J
        t.step1_s = time.perf_counter() - tic
        tic = time.perf_counter()
        s = self._scratch
        mujoco.mj_copyData(s, m, data)
        s.ctrl[:] = self.controls.ctrl(a0)
        mujoco.mj_step2(m, s)
        qvel0 = s.qvel.copy()
        t.base_s = time.perf_counter() - tic
        if refresh or self._B is None or self._age >= self.reuse:
            self._B = joint_space_map(m, s, self.controls.E, self.backend, t, self._symbolic)
            self._age = 0
            t.refreshed = True
        self._age += 1
        self.timing = t
        B = self._B
        return AffineMap(a0=a0, v0=J @ qvel0, H=J @ B, qvel0=qvel0, B=B)


def make_linearizer(model: mujoco.MjModel, site_ids: np.ndarray, controls: ControlMap, config):
    """The linearizer a :class:`~converter.inverse.tracker.TrackingConfig` asks for.

    ``config.derivative``: ``"analytic"`` (:class:`AnalyticLinearizer`, with ``config.reuse`` and
    ``config.factor_backend``) or ``"fd"`` (:class:`FiniteDifferenceLinearizer`, with
    ``config.fd_delta`` and ``config.threads``).
    """
    kind = getattr(config, "derivative", "fd")
    if kind == "analytic":
        return AnalyticLinearizer(model, site_ids, controls, reuse=int(getattr(config, "reuse", 1)),
                                  backend=getattr(config, "factor_backend", "auto"))
    if kind == "fd":
        return FiniteDifferenceLinearizer(model, site_ids, controls, delta=config.fd_delta, threads=config.threads)
    raise ValueError(f"unknown derivative {kind!r}")
