"""The presolve (converter.inverse.presolve): CHOLMOD solves MuJoCo's constraint problem first and
MuJoCo certifies the result. References: MuJoCo's own ``mj_step2`` from its default warm start, a
fresh factorisation for the low-rank correction, and the tracker with the presolve switched off."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from converter.inverse.controls import build_control_map
from converter.inverse.metric import MetricAssembler
from converter.inverse.presolve import LowRankCorrected, StepPresolver
from converter.inverse.tracker import Tracker, TrackingConfig
from converter.sparse import SpdSolver


def _presolved_vs_mujoco(m, d, ctrl, steps):
    """(presolve result, MuJoCo's plain step, the warm-started step) from d's state with ctrl."""
    work = steps.copy_data(m, d)
    mujoco.mj_step1(m, work)
    pre = StepPresolver(m, MetricAssembler(m), SpdSolver()).presolve(work, ctrl, work.qacc_warmstart)
    plain, warm = steps.copy_data(m, work), steps.copy_data(m, work)
    plain.ctrl[:] = warm.ctrl[:] = ctrl
    warm.qacc_warmstart[:] = pre.qacc
    mujoco.mj_step2(m, plain)
    mujoco.mj_step2(m, warm)
    return pre, plain, warm, work


@pytest.mark.parametrize("fixture", ["synth", "jaw"])
def test_presolved_step_is_mujocos_and_certified(fixture, request, steps):
    """The presolved acceleration is MuJoCo's solution; from it MuJoCo stops at zero iterations."""
    fx = request.getfixturevalue(fixture)
    m, controls, d = fx[0], fx[1], fx[3]
    rng = np.random.default_rng(2)
    a = fx[4] + rng.uniform(0, 0.1, controls.n) if fixture == "jaw" else rng.uniform(0, 1, controls.n)
    pre, plain, warm, work = _presolved_vs_mujoco(m, d, controls.ctrl(np.clip(a, 0, 1)), steps)
    assert pre is not None and pre.converged
    if fixture == "jaw":
        assert work.nefc > 0  # the posterior-wall limit row is in play
    # MuJoCo's own solve stops at its tolerance (1e-8 of the cost scale): ~1e-8 of the change apart
    change = np.linalg.norm(plain.qvel - work.qvel)
    assert np.linalg.norm(pre.qacc - plain.qacc) * m.opt.timestep <= 1e-6 * change
    assert warm.solver_niter[0] == 0
    assert np.linalg.norm(warm.qvel - plain.qvel) <= 1e-6 * change


def test_low_rank_correction_equals_a_fresh_factorisation(jaw, steps):
    """H + sum of the constraint rows' D j j' solved by Woodbury from the factor of H equals the
    factorised sum."""
    m, controls, sites, d, a_open = jaw
    s = steps.copy_data(m, d)
    s.ctrl[:] = controls.ctrl(a_open)
    mujoco.mj_forward(m, s)
    from converter.inverse.metric import efc_jacobian

    rows = np.arange(s.nefc)
    assert len(rows) > 0
    asm, solver = MetricAssembler(m), SpdSolver()
    none = asm.assemble(s, constraint_rows=np.zeros(0, int))
    every = asm.assemble(s, constraint_rows=rows)
    J, D = efc_jacobian(m, s), np.asarray(s.efc_D[: s.nefc])
    rhs = np.random.default_rng(0).standard_normal((m.nv, 3))
    added = LowRankCorrected.build(solver.factorize(none), {}, rows, np.ones(len(rows), bool), J, D)
    np.testing.assert_allclose(added.solve(rhs), SpdSolver().solve(every, rhs), rtol=1e-9, atol=1e-12)
    removed = LowRankCorrected.build(solver.factorize(every), {}, rows, np.zeros(len(rows), bool), J, D)
    np.testing.assert_allclose(removed.solve(rhs), SpdSolver().solve(none, rhs), rtol=1e-9, atol=1e-12)


def test_tracking_with_and_without_presolve_is_the_same(jaw_hyoid_handle, programs):
    """The presolve changes where MuJoCo's solve starts, not the steps: the same tracking run to the
    solver's tolerance, with every real step certified."""
    h = jaw_hyoid_handle
    m = h.model
    controls = build_control_map(h.index, h.actuator_id, m.nu, None, bilateral=True)
    names = ["marker_lowerincisor", "marker_ltmj", "marker_hyoidCom"]
    sites = np.array([h.site_id[s] for s in names])
    prog = programs.random_program(controls.n, 0.05, np.random.default_rng(5), high=0.2)
    targets, _ = programs.forward_targets(m, controls, prog, sites, names, ["jaw", "jaw", "hyoid"], 0.05)
    runs = {p: Tracker(m, controls, sites, targets, TrackingConfig(presolve=p)).run() for p in (True, False)}
    on, off = runs[True], runs[False]
    assert on.timing.n_certified == on.timing.n_tracked > 0 and off.timing.n_certified < off.timing.n_tracked
    np.testing.assert_allclose(on.qpos, off.qpos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(on.activations, off.activations, rtol=0, atol=1e-6)


def test_a_presolve_that_keeps_failing_leaves_the_steps_to_mujoco(synth, steps):
    m, controls, sites, d = synth
    work = steps.copy_data(m, d)
    mujoco.mj_step1(m, work)
    never = StepPresolver(m, MetricAssembler(m), SpdSolver(), gradient_tolerance=0.0)  # cannot converge
    results = [never.presolve(work, controls.ctrl(np.full(controls.n, 0.3)), work.qacc_warmstart) for _ in range(25)]
    assert all(r is not None and not r.converged for r in results[:20])
    assert not never.enabled and all(r is None for r in results[20:])
    assert m.opt.tolerance == 1e-8  # the no-solve pass restored the model's tolerance


def test_a_presolve_mujoco_does_not_certify_is_switched_off(synth, steps):
    """Converged by its own test but not certified by MuJoCo (as on a model whose step MuJoCo does
    not converge): after 20 steps the presolver leaves the steps to MuJoCo."""
    m, controls, sites, d = synth
    work = steps.copy_data(m, d)
    mujoco.mj_step1(m, work)
    p = StepPresolver(m, MetricAssembler(m), SpdSolver())
    uncertified = steps.copy_data(m, work)
    uncertified.solver_niter[0] = 3  # what the caller's finished step would report
    for _ in range(20):
        assert p.presolve(work, controls.ctrl(np.full(controls.n, 0.3)), work.qacc_warmstart) is not None
        p.record(uncertified)
    assert not p.enabled and p.presolve(work, controls.ctrl(np.full(controls.n, 0.3)), work.qacc_warmstart) is None


@pytest.mark.parametrize("fixture", ["synth", "jaw"])
def test_the_terms_pass_collects_what_a_newton_pass_would(fixture, request, steps):
    """The terms scratch runs under CG (no direct smooth solve in MuJoCo 4.1); every term the
    presolve reads is the one a Newton pass gives, and the model's options are restored."""
    fx = request.getfixturevalue(fixture)
    m, controls, d = fx[0], fx[1], fx[3]
    work = steps.copy_data(m, d)
    mujoco.mj_step1(m, work)
    ctrl = controls.ctrl(np.full(controls.n, 0.3))
    solver, tolerance = m.opt.solver, m.opt.tolerance
    pre = StepPresolver(m, MetricAssembler(m), SpdSolver())
    cg = steps.copy_data(m, pre.terms(work, ctrl))
    assert (m.opt.solver, m.opt.tolerance) == (solver, tolerance)
    newton = steps.copy_data(m, work)
    newton.ctrl[:] = ctrl
    m.opt.tolerance = 1e10
    try:
        mujoco.mj_forwardSkip(m, newton, mujoco.mjtStage.mjSTAGE_VEL, 1)
    finally:
        m.opt.tolerance = tolerance
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    for name in ("qfrc_smooth", "efm_c", "efm_ca", "efm_diag", "efm_K_val", "efm_ts", "efm_as", "M",
                 "qfrc_actuator", "qfrc_passive"):
        np.testing.assert_array_equal(np.asarray(getattr(cg, name)), np.asarray(getattr(newton, name)), name)
    n = newton.nefc
    assert cg.nefc == n
    np.testing.assert_array_equal(cg.efc_D[:n], newton.efc_D[:n])
    np.testing.assert_array_equal(cg.efc_aref[:n], newton.efc_aref[:n])


@pytest.mark.parametrize("fixture", ["synth", "jaw"])
def test_finishing_at_a_presolved_start_is_mujocos_newton_step(fixture, request, steps):
    """step2_from_presolved gives MuJoCo's certified Newton step to the bit, leaves the warning
    counters alone, and falls back to MuJoCo's own Newton solve from a start it cannot certify."""
    from converter.inverse.presolve import step2_from_presolved

    fx = request.getfixturevalue(fixture)
    m, controls, d = fx[0], fx[1], fx[3]
    rng = np.random.default_rng(5)
    ctrl = controls.ctrl(np.clip(rng.uniform(0, 0.2, controls.n), 0, 1))
    pre, _, newton, work = _presolved_vs_mujoco(m, d, ctrl, steps)
    assert pre.converged and newton.solver_niter[0] == 0

    def start(qacc):
        x = steps.copy_data(m, work)
        x.ctrl[:] = ctrl
        x.qacc_warmstart[:] = qacc
        return x

    ours = start(pre.qacc)
    warnings = [w.number for w in ours.warning]
    certified = step2_from_presolved(m, ours, lambda: pytest.fail("a certified start must not be reset"))
    assert certified == (work.nefc > 0)  # without constraint rows the step is MuJoCo's smooth solve
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    np.testing.assert_array_equal(ours.qvel, newton.qvel)
    np.testing.assert_array_equal(ours.qpos, newton.qpos)
    assert [w.number for w in ours.warning] == warnings

    if work.nefc == 0:
        return
    far = pre.qacc + 50.0 * rng.standard_normal(m.nv)  # no certificate from here
    reference, ours = start(far), start(far)
    mujoco.mj_step2(m, reference)
    resets = []

    def reset():
        resets.append(1)
        mujoco.mj_copyData(ours, m, start(far))

    assert not step2_from_presolved(m, ours, reset)
    assert resets == [1] and reference.solver_niter[0] > 0
    np.testing.assert_array_equal(ours.qvel, reference.qvel)
