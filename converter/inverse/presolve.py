"""Presolve MuJoCo's discrete step with CHOLMOD and hand it over as a warm start that MuJoCo certifies.

Each ``mj_step2`` of an exported model ends in a Newton solve of MuJoCo's constraint problem in
its effective metric (:mod:`converter.inverse.metric`): minimise over ``qacc``

    1/2 qacc' A qacc - b' qacc + s(J qacc - aref),     b = qfrc_smooth + efm_c + efm_ca,

with ``s`` the piecewise-quadratic constraint cost. MuJoCo 4.0.1 factorises the whole Hessian for
every Newton iteration (minimum-degree ordering, symbolic and numeric Cholesky, ~13 ms on
jaw_hyoid_tongue), but it skips all of that when the warm start ``qacc_warmstart`` already meets
its tolerance: a duality-gap certificate and the gradient test prove convergence at zero
iterations (changelog 4.0.1, "Warmstart" in ``computation/index.rst``). :class:`StepPresolver`
computes that point with CHOLMOD's supernodal factorisation and the symbolic analysis kept per
sparsity pattern (:class:`converter.sparse.SpdSolver`):

1. *Terms.* A scratch copy of the data runs MuJoCo's acceleration and constraint stages for the
   step's controls with the tolerance raised out of reach and the CG solver, so its solves stop at
   once but every control-dependent term is MuJoCo's own: actuator forces, the Peck muscles' metric
   terms (``efm_as``, ``efm_ca``) and the constraint impedances (``efc_D``) that depend on them. (CG,
   because MuJoCo 4.1 solves ``qacc_smooth`` under Newton by a direct Cholesky of M + S whatever the
   tolerance, changelog 4.1.0 item 13: 7.3 ms of a 1.1 ms pass on jaw_hyoid_tongue; the terms are
   the same to the last bit under both solvers, tested.)
2. *Newton.* From a starting ``qacc`` (the previous step's solution, or the tracker's prediction):
   ``mj_constraintUpdate`` gives the constraint zones, forces and ``qfrc_constraint`` at that
   point; the Hessian is the metric with the rows in their quadratic zone; the gradient
   ``A qacc - b - qfrc_constraint``; one Newton step (the cost is quadratic within a zone, so a
   step that keeps every zone lands on the minimiser). Where a few rows changed zone (a contact
   closing or opening), the next step uses the new zones' Hessian through a Woodbury correction
   of the same factor. It stops when MuJoCo's own gradient test holds with a margin.
3. *Hand-over.* The caller puts the result in ``qacc_warmstart`` and finishes the step with
   :func:`step2_from_presolved`: MuJoCo verifies it and returns at zero iterations. The step is
   MuJoCo's: if the presolve is off in any way (a zone it got wrong, a term it missed), the
   certificate fails and MuJoCo's own Newton iterations take over from that start, as for any
   warm start.

The Hessian's factor is also the one the analytic derivative needs (``B = h A^-1 R' g E``,
:mod:`converter.inverse.linearize`), so a refresh of ``B`` costs only its column solves.

Measured on jaw_hyoid_tongue mid-/a/ (``benchmarks/inverse.py``): every base-point and real step
certified at zero iterations, one factorisation per presolve (Woodbury steps in about half of
them), 10-13 ms per presolve against 13-15 ms for MuJoCo's own solve, and the inverse step 44 ms
instead of 58-70 ms (the base point's factor also serves ``B``).

Not covered (``presolve`` returns ``None``; use MuJoCo's solve): elliptic friction cones, the PGS
solver, models without the effective metric (``integrator`` other than ``"discrete"``), and models
whose step Hessian is not positive definite as assembled (MuJoCo clamps such pivots; an inverted
element can cause it): the presolver then switches itself off.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import mujoco
import numpy as np

from converter.inverse.metric import MetricAssembler, efc_jacobian
from converter.sparse import LowerCSC, NotPositiveDefinite, SpdFactor, SpdSolver

log = logging.getLogger(__name__)

#: MuJoCo's tolerance on the scratch that only collects the step's terms: out of reach, so its
#: solver stops at the first check.
_NO_SOLVE_TOLERANCE = 1e10


#: The warnings MuJoCo 4.1's iterative smooth solve raises under CG on flex models (the
#: preconditioned M + K solve stopping under-converged, reported as a singular inertia).
_CG_SMOOTH_WARNINGS = (int(mujoco.mjtWarning.mjWARN_INERTIA),)


@contextmanager
def _options(model: mujoco.MjModel, **values) -> Iterator[None]:
    """Set fields of ``model.opt`` for the duration of the block, then restore them."""
    saved = {k: getattr(model.opt, k) for k in values}
    for k, v in values.items():
        setattr(model.opt, k, v)
    try:
        yield
    finally:
        for k, v in saved.items():
            setattr(model.opt, k, v)


def step2_from_presolved(model: mujoco.MjModel, data: mujoco.MjData, reset: Callable[[], None]) -> bool:
    """Finish the step in ``data`` (after ``mj_step1``, its ``qacc_warmstart`` a converged presolve)
    at that start; True when MuJoCo certified it (zero iterations, ``qacc`` the warm start).

    The step is first run under the CG solver: both solvers exit at zero iterations on the same
    duality-gap certificate (Newton also asks for the gradient criterion, which a converged presolve
    meets with a margin), and then ``qacc`` is the warm start under either, to the bit; but under
    Newton MuJoCo 4.1 first solves ``qacc_smooth`` by a direct Cholesky of M + S (changelog 4.1.0
    item 13), ~5 ms of a 6 ms certified ``mj_step2`` on jaw_hyoid_tongue, where CG's smooth solve is
    iterative and its result unused (1.3 ms). The under-converged smooth CG raises
    ``mjWARN_INERTIA``; it is kept from printing and from the counters. If the start is not
    certified, ``reset()`` must put ``data`` back at its state before this call, and the step is
    MuJoCo's own Newton solve from that start. Without constraint rows the step is MuJoCo's
    smooth solve itself, run as it is.
    """
    if data.nefc == 0:  # no constraint solve: the step is the smooth solve, which must be MuJoCo's own
        mujoco.mj_step2(model, data)
        return False
    warm = np.array(data.qacc_warmstart)
    saved = [(int(data.warning[w].number), int(data.warning[w].lastinfo)) for w in _CG_SMOOTH_WARNINGS]
    for w, (number, _) in zip(_CG_SMOOTH_WARNINGS, saved):
        data.warning[w].number = max(number, 1)  # MuJoCo prints a warning only on its first count
    try:
        with _options(model, solver=mujoco.mjtSolver.mjSOL_CG):
            mujoco.mj_step2(model, data)
    finally:
        for w, (number, lastinfo) in zip(_CG_SMOOTH_WARNINGS, saved):
            data.warning[w].number, data.warning[w].lastinfo = number, lastinfo
    if int(data.solver_niter[0]) == 0 and np.array_equal(np.asarray(data.qacc), warm):
        return True
    reset()
    mujoco.mj_step2(model, data)
    return False


@dataclass
class LowRankCorrected:
    """The factor of H + U S U' (S = diag(+-1)) from the factor of H, by Woodbury: the Hessian of
    constraint zones that differ from the factorised ones in a few rows."""

    factor: SpdFactor
    U: np.ndarray  # (nv, k) sqrt(D_r) j_r of the changed rows
    HU: np.ndarray  # H^-1 U
    capacitance: np.ndarray  # S^-1 + U' H^-1 U

    @classmethod
    def build(cls, factor: SpdFactor, cache: dict, rows: np.ndarray, entered: np.ndarray, J,
              D: np.ndarray) -> LowRankCorrected:
        """For ``rows`` that entered (``entered`` True) or left the quadratic zone; ``cache`` keeps
        H^-1 u_r per row across calls with the same ``factor``."""
        U = (J[rows].toarray() * np.sqrt(D[rows])[:, None]).T
        need = [k for k, r in enumerate(rows) if int(r) not in cache]
        if need:
            Y = factor.solve(U[:, need])
            for col, k in enumerate(need):
                cache[int(rows[k])] = Y[:, col]
        HU = np.column_stack([cache[int(r)] for r in rows])
        return cls(factor, U, HU, np.diag(np.where(entered, 1.0, -1.0)) + U.T @ HU)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        x = self.factor.solve(rhs)
        return x - self.HU @ np.linalg.solve(self.capacitance, self.U.T @ x)


@dataclass
class PresolveResult:
    """A presolved step: its acceleration, and the Hessian (metric at the final zones) and factor."""

    qacc: np.ndarray
    metric: LowerCSC  # the factorised metric (its zones may differ from the final ones in a few rows)
    factor: SpdFactor | LowRankCorrected
    newton_steps: int  # Hessian factorisations
    converged: bool  # MuJoCo's gradient test passed with margin (``gradient_tolerance``); then
    # ``factor`` solves with the Hessian of the final constraint zones


@dataclass
class PresolveStats:
    """Counts over the presolves of one :class:`StepPresolver`."""

    calls: int = 0
    unsupported: int = 0
    newton_steps: int = 0
    low_rank_steps: int = 0
    converged: int = 0
    recorded: int = 0  # steps whose outcome the caller reported (:meth:`StepPresolver.record`)
    certified: int = 0  # ... of which MuJoCo finished at zero iterations


@dataclass
class StepPresolver:
    """Solves the constraint problem of ``mj_step2`` ahead of MuJoCo (module docstring).

    Args:
        model: the compiled model (``integrator="discrete"``, Newton or CG solver).
        assembler: the metric assembler (shared with the derivative: one set of patterns).
        solver: the SPD solver (shared likewise: one set of symbolic analyses).
        max_newton_steps: Newton steps (each a fresh Hessian factorisation) before giving up;
            MuJoCo then finishes from there.
        max_low_rank: after a Newton step, zones that changed for at most this many constraint
            rows are handled by a low-rank (Woodbury) correction of the factorised Hessian.
        max_iterations: Newton steps with or without a new factorisation.
        gradient_tolerance: stop where MuJoCo's scaled gradient norm (||g|| / (meaninertia nv),
            its own test) is below this fraction of ``opt.tolerance``.
    """

    model: mujoco.MjModel
    assembler: MetricAssembler
    solver: SpdSolver
    max_newton_steps: int = 2
    max_low_rank: int = 12
    max_iterations: int = 6
    gradient_tolerance: float = 1e-3
    stats: PresolveStats = field(default_factory=PresolveStats)
    enabled: bool = True
    _scratch: mujoco.MjData | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self._scratch = mujoco.MjData(self.model)

    def supported(self) -> bool:
        m = self.model
        return (m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE
                and m.opt.solver != mujoco.mjtSolver.mjSOL_PGS
                and m.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC)

    def terms(self, data: mujoco.MjData, ctrl: np.ndarray) -> mujoco.MjData:
        """A scratch copy of ``data`` (after ``mj_step1``) with every stage of ``mj_step2`` but the
        solve done for ``ctrl``: MuJoCo's actuation, smooth forces, metric terms and impedances.

        The model's ``opt.tolerance`` and ``opt.solver`` are changed for the duration of this call
        and restored after it (so do not step the same model from another thread meanwhile)."""
        m, s = self.model, self._scratch
        mujoco.mj_copyData(s, m, data)
        s.ctrl[:] = ctrl
        with _options(m, tolerance=_NO_SOLVE_TOLERANCE, solver=mujoco.mjtSolver.mjSOL_CG):
            mujoco.mj_forwardSkip(m, s, mujoco.mjtStage.mjSTAGE_VEL, 1)
        return s

    def presolve(self, data: mujoco.MjData, ctrl: np.ndarray, qacc0: np.ndarray) -> PresolveResult | None:
        """The step's acceleration from ``data`` (after ``mj_step1``) with ``ctrl``, starting at
        ``qacc0``; ``None`` where the presolve does not apply (then let MuJoCo solve).

        A model on which it keeps failing is left to MuJoCo from then on, since the presolve would
        only add its cost: after 20 calls, when fewer than half converged or (as reported through
        :meth:`record`) fewer than half of the steps were certified by MuJoCo."""
        self.stats.calls += 1
        if not self.supported() or not self.enabled:
            self.stats.unsupported += 1
            return None
        result = self._presolve(data, ctrl, qacc0)
        st = self.stats
        successes = min(st.converged, st.certified) if st.recorded else st.converged
        if st.calls >= 20 and successes < 0.5 * st.calls:
            log.info("presolve converged in %d and was certified in %d of %d steps: leaving the steps to MuJoCo",
                     self.stats.converged, self.stats.certified, self.stats.calls)
            self.enabled = False
        return result

    def record(self, data: mujoco.MjData) -> None:
        """Note whether MuJoCo certified the presolved start of the step just finished in ``data``."""
        self.stats.recorded += 1
        self.stats.certified += int(int(data.solver_niter[0]) == 0)

    def _presolve(self, data: mujoco.MjData, ctrl: np.ndarray, qacc0: np.ndarray) -> PresolveResult | None:
        m = self.model
        s = self.terms(data, ctrl)
        if not s.efm_active:
            self.stats.unsupported += 1
            return None
        n = s.nefc
        b = np.asarray(s.qfrc_smooth) + np.asarray(s.efm_c) + np.asarray(s.efm_ca)
        J = efc_jacobian(m, s)
        aref = np.asarray(s.efc_aref[:n], float)
        D = np.asarray(s.efc_D[:n], float)
        quadratic = int(mujoco.mjtConstraintState.mjCNSTRSTATE_QUADRATIC)
        gtol = self.gradient_tolerance * float(m.opt.tolerance) * m.stat.meaninertia * max(1, m.nv)
        q = np.asarray(qacc0, float).copy()
        metric = factor = fzone = g = None
        steps = 0
        converged = False
        low_rank: dict[int, np.ndarray] = {}  # row -> H^-1 (sqrt(D) j) with H the factorised metric

        def hessian(zone: np.ndarray, changed: np.ndarray) -> SpdFactor | LowRankCorrected:
            """The Hessian of ``zone``: the factor, or its Woodbury correction for the ``changed`` rows."""
            if not len(changed):
                return factor
            return LowRankCorrected.build(factor, low_rank, changed, np.isin(changed, zone), J, D)

        for _ in range(self.max_iterations):
            mujoco.mj_constraintUpdate(m, s, J @ q - aref if n else np.zeros(0), None)
            zone = np.flatnonzero(np.asarray(s.efc_state[:n]) == quadratic)
            if factor is not None:
                g = self._gradient(metric, fzone, J, D, b, s, q)
                if np.linalg.norm(g) <= gtol:
                    converged = True
                    break
            changed = zone if fzone is None else np.setxor1d(zone, fzone)
            if factor is None or len(changed) > self.max_low_rank:
                if steps == self.max_newton_steps:
                    break
                # a Newton step with the Hessian of this zone, factorised
                fzone, low_rank, changed = zone, {}, np.zeros(0, np.int64)
                metric = self.assembler.assemble(s, constraint_rows=zone, J=J)
                try:
                    factor = self.solver.factorize(metric)
                except NotPositiveDefinite as exc:
                    # a model property (e.g. an inverted element's stiffness): MuJoCo's own
                    # factorisation clamps such pivots; leave this model's steps to it
                    log.info("presolve disabled: the step's Hessian is %s", exc)
                    self.enabled = False
                    self.stats.unsupported += 1
                    return None
                if g is None:  # the first step: no metric to take the gradient from before
                    g = self._gradient(metric, fzone, J, D, b, s, q)
                steps += 1
            else:
                # the zones of a few rows changed: the Newton step of the new zones by Woodbury
                self.stats.low_rank_steps += 1
            q = q - hessian(zone, changed).solve(g)
        self.stats.newton_steps += steps
        self.stats.converged += int(converged)
        if metric is None:  # max_newton_steps == 0
            return None
        final = hessian(zone, np.setxor1d(zone, fzone)) if converged else factor
        return PresolveResult(q, metric, final, steps, converged)

    @staticmethod
    def _gradient(metric: LowerCSC, zone: np.ndarray, J, D: np.ndarray, b: np.ndarray, s: mujoco.MjData,
                  q: np.ndarray) -> np.ndarray:
        """MuJoCo's cost gradient A q - b - qfrc_constraint at q (``s`` after ``mj_constraintUpdate``
        at q); A q from ``metric`` less its quadratic constraint rows ``zone``."""
        Aq = metric.matvec(q)
        if len(zone):
            Jz = J[zone]
            Aq = Aq - Jz.T @ (D[zone] * (Jz @ q))
        return Aq - b - np.asarray(s.qfrc_constraint)
