"""The analytic affine map (MuJoCo's effective metric, one sparse factorisation) against real steps
and finite differences.

* Fixed-gain actuators (the constant-force fibres of the synthetic flex, like the tongue's):
  ``qvel_next`` is affine in ctrl, so the analytic map must predict a real ``mj_step`` for *random*
  activations within 1e-6 relative (issue 6's affine-map test; measured 2e-9).
* Peck muscles (jaw_hyoid, ``gaintype="muscle"``): the map is a tangent, exact only at a0. Against a
  centred finite difference of the real step it is within 2 % (5 % for the worst column) (measured 5e-4 .. 7e-3
  relative in Frobenius norm): MuJoCo also corrects each constraint row's impedance by the
  effective metric's diagonal, which the muscles' ctrl-dependent metric terms change; that small
  dependence is not differentiated.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from converter.inverse.linearize import (
    AnalyticLinearizer,
    FiniteDifferenceLinearizer,
    _gain_and_slopes,
    joint_space_map,
)
from converter.inverse.metric import MetricAssembler, effective_metric, quadratic_rows
from converter.sparse import SpdSolver, cholmod_available

BACKENDS = ["splu", pytest.param("cholmod", marks=pytest.mark.skipif(not cholmod_available(),
                                                                      reason="cvxopt not installed"))]


@pytest.mark.parametrize("backend", BACKENDS)
def test_fixed_gain_map_predicts_real_steps_for_random_activations(synth, backend, steps):
    m, controls, sites, d = synth
    lin = AnalyticLinearizer(m, sites, controls, backend=backend)
    work = steps.copy_data(m, d)
    rng = np.random.default_rng(4)
    amap = lin.linearize(work, rng.uniform(0, 1, controls.n))
    assert work.time == d.time and np.array_equal(work.qpos, d.qpos)  # not advanced
    worst = steps.worst_random_error(amap, lin.last_jacobian, m, d, controls, rng)
    print(f"synthetic flex, analytic ({backend}): worst relative error {worst:.1e}")
    assert worst < 1e-6, worst


def test_analytic_equals_finite_differences_and_base_point_is_the_real_step(synth, steps):
    m, controls, sites, d = synth
    a0 = np.full(controls.n, 0.4)
    an = AnalyticLinearizer(m, sites, controls).linearize(steps.copy_data(m, d), a0)
    fd = FiniteDifferenceLinearizer(m, sites, controls, delta=0.1).linearize(steps.copy_data(m, d), a0)
    np.testing.assert_array_equal(an.qvel0, fd.qvel0)
    np.testing.assert_allclose(an.qvel0, steps.real_next(m, d, controls, a0), rtol=0, atol=1e-14)
    assert np.linalg.norm(an.B - fd.B) / np.linalg.norm(fd.B) < 1e-8


def test_reuse_keeps_the_slope_and_refreshes_every_k(synth, steps):
    m, controls, sites, d = synth
    lin = AnalyticLinearizer(m, sites, controls, reuse=3)
    work = steps.copy_data(m, d)
    a = np.full(controls.n, 0.2)
    refreshed, Bs = [], []
    for _ in range(5):
        amap = lin.linearize(work, a)
        refreshed.append(lin.timing.refreshed)
        Bs.append(amap.B)
        # the base point is the real step of this state every time
        np.testing.assert_allclose(amap.qvel0, steps.real_next(m, work, controls, a), rtol=0, atol=1e-14)
        work.ctrl[:] = controls.ctrl(a)
        mujoco.mj_step2(m, work)
    assert refreshed == [True, False, False, True, False]
    assert Bs[1] is Bs[0] and Bs[3] is not Bs[0]
    lin.linearize(work, a, refresh=True)
    assert lin.timing.refreshed
    lin.invalidate()  # what the tracker does after a mispredicted step (reuse_tolerance)
    lin.linearize(work, a)
    assert lin.timing.refreshed


@pytest.mark.parametrize("backend", BACKENDS)
def test_pattern_reuse_gives_the_same_map(synth, steps, backend):
    """The assembler's cached scatter and the solver's kept symbolic analysis change nothing."""
    m, controls, sites, d = synth
    s = steps.copy_data(m, d)
    s.ctrl[:] = controls.ctrl(np.full(controls.n, 0.3))
    mujoco.mj_step(m, s)  # a finished step: metric terms and constraint rows
    assembler, solver = MetricAssembler(m), SpdSolver(backend)
    fresh = joint_space_map(m, s, controls.E, solver=SpdSolver(backend))
    first = joint_space_map(m, s, controls.E, assembler=assembler, solver=solver)
    again = joint_space_map(m, s, controls.E, assembler=assembler, solver=solver)
    assert assembler.hits == 1 and solver.symbolic_reused == (1 if backend == "cholmod" else 0)
    np.testing.assert_array_equal(first, fresh)
    np.testing.assert_array_equal(again, fresh)
    s.qpos[:] += 1e-4  # another state: other values, maybe another pattern (then a new analysis)
    mujoco.mj_step(m, s)
    np.testing.assert_allclose(joint_space_map(m, s, controls.E, assembler=assembler, solver=solver),
                               joint_space_map(m, s, controls.E, solver=SpdSolver(backend)), rtol=0, atol=1e-15)


def test_metric_is_the_step_response_to_applied_forces(jaw, steps):
    """h A^-1 = d qvel_next / d qfrc_applied (finite differences over all 9 dofs), with the active set
    decided from the solution (the jaw's limit row carries force)."""
    m, controls, sites, d, a0 = jaw
    lin = AnalyticLinearizer(m, sites, controls)
    lin.linearize(steps.copy_data(m, d), a0)
    s = lin._scratch
    A = effective_metric(m, s).toarray()
    assert len(quadratic_rows(m, s)) == 2
    base = steps.real_next(m, d, controls, a0)
    G = np.column_stack([(steps.real_next(m, d, controls, a0, 1e-4 * np.eye(m.nv)[i]) - base) / 1e-4
                         for i in range(m.nv)])
    rel = np.linalg.norm(m.opt.timestep * np.linalg.inv(A) - G) / np.linalg.norm(G)
    assert rel < 1e-8, rel


def test_peck_slopes_match_mujoco_metric_terms(jaw, steps):
    """u * max(0, -d gain / d length) from mju_muscleGain equals the stiffness MuJoCo put in the metric."""
    m, controls, sites, d, a0 = jaw
    rng = np.random.default_rng(0)
    lin = AnalyticLinearizer(m, sites, controls)
    lin.linearize(steps.copy_data(m, d), np.clip(a0 + rng.uniform(0, 0.2, controls.n), 0, 1))
    s = lin._scratch
    assert s.nefmA > 0
    h = m.opt.timestep
    for t in range(s.nefmA):
        k = int(s.efm_aid[t])
        _, dgl, _ = _gain_and_slopes(m, s, k)
        assert max(0.0, -s.ctrl[k] * dgl) == pytest.approx(s.efm_ak[t] / h, rel=1e-5, abs=1e-9)


def test_peck_tangent_against_centred_differences(jaw, steps):
    m, controls, sites, d, a_open = jaw
    rng = np.random.default_rng(0)
    for a0 in (a_open, np.clip(a_open + rng.uniform(0, 0.2, controls.n), 0, 1)):
        an = AnalyticLinearizer(m, sites, controls).linearize(steps.copy_data(m, d), a0)
        eps = 1e-5
        cols = []
        for j in range(controls.n):
            e = eps * np.eye(controls.n)[j]
            lo = a0 - e if a0[j] >= eps else a0
            cols.append((steps.real_next(m, d, controls, a0 + e) - steps.real_next(m, d, controls, lo)) / (a0[j] + eps - lo[j]))
        Bc = np.column_stack(cols)
        rel = np.linalg.norm(an.B - Bc) / np.linalg.norm(Bc)
        col = np.linalg.norm(an.B - Bc, axis=0) / np.linalg.norm(Bc, axis=0)
        print(f"Peck tangent: relative error {rel:.1e} (worst column {col.max():.1e})")
        assert rel < 2e-2 and col.max() < 5e-2, (rel, col)


def test_warm_start_at_the_prediction_keeps_the_real_step(jaw, steps):
    """The tracker starts MuJoCo's Newton solve of the real step at the map's prediction: the step
    is the same (to the solver's tolerance) and takes no more iterations."""
    m, controls, sites, d, a_open = jaw
    lin = AnalyticLinearizer(m, sites, controls)
    work = steps.copy_data(m, d)
    mujoco.mj_step1(m, work)
    amap = lin.linearize(work, a_open, step1_done=True)
    rng = np.random.default_rng(3)
    for _ in range(3):
        a = np.clip(a_open + rng.uniform(-0.05, 0.05, controls.n), 0, 1)
        cold, warm = steps.copy_data(m, work), steps.copy_data(m, work)
        for e in (cold, warm):
            e.ctrl[:] = controls.ctrl(a)
        warm.qacc_warmstart[:] = (amap.predict_qvel(a) - warm.qvel) / m.opt.timestep
        mujoco.mj_step2(m, cold)
        mujoco.mj_step2(m, warm)
        change = np.linalg.norm(cold.qvel - amap.qvel0)
        assert np.linalg.norm(warm.qvel - cold.qvel) <= 1e-6 * change
        assert warm.solver_niter[0] <= cold.solver_niter[0]
