"""The affine map a -> next-step marker velocities against real MuJoCo steps.

* Constant-force fibres (fixed-gain actuators): the map is affine, so the secant prediction must
  match a real step for *random* activations within 1e-6 relative (issue 6 acceptance).
* Peck muscles (jaw_hyoid): under ``discrete`` the map is curved (the muscle's length stiffness
  u dF/dl enters the implicit metric), so the prediction is exact only at the linearisation point and
  its error is second order in the change of activation; measured and bounded here.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from converter.inverse.linearize import FiniteDifferenceLinearizer


@pytest.mark.parametrize("delta", [1e-3, 0.2])
def test_constant_force_map_is_affine_for_random_activations(synth, delta, steps):
    m, controls, sites, d = synth
    lin = FiniteDifferenceLinearizer(m, sites, controls, delta=delta)
    work = mujoco.MjData(m)
    mujoco.mj_copyData(work, m, d)
    rng = np.random.default_rng(1)
    a0 = rng.uniform(0, 1, controls.n)
    amap = lin.linearize(work, a0)
    worst = steps.worst_random_error(amap, lin.last_jacobian, m, d, controls, rng)
    assert worst < 1e-6, worst


def test_linearizer_does_not_advance_and_base_point_is_the_real_step(synth, steps):
    m, controls, sites, d = synth
    lin = FiniteDifferenceLinearizer(m, sites, controls, delta=0.05)
    work = mujoco.MjData(m)
    mujoco.mj_copyData(work, m, d)
    a0 = np.full(controls.n, 0.4)
    amap = lin.linearize(work, a0)
    assert work.time == d.time and np.array_equal(work.qpos, d.qpos)
    np.testing.assert_allclose(amap.qvel0, steps.real_next(m, d, controls, a0), rtol=0, atol=1e-14)
    # finishing the step on the linearised data equals a plain mj_step
    work.ctrl[:] = controls.ctrl(a0)
    mujoco.mj_step2(m, work)
    np.testing.assert_allclose(work.qvel, amap.qvel0, rtol=0, atol=1e-14)


def test_threads_give_the_same_map(synth):
    m, controls, sites, d = synth
    a0 = np.full(controls.n, 0.2)
    maps = []
    for threads in (1, 2):
        lin = FiniteDifferenceLinearizer(m, sites, controls, delta=0.1, threads=threads)
        work = mujoco.MjData(m)
        mujoco.mj_copyData(work, m, d)
        maps.append(lin.linearize(work, a0))
        lin.close()
    np.testing.assert_array_equal(maps[0].H, maps[1].H)


def test_bound_side_secant_stays_inside_the_box(synth, steps):
    """A control at 1 is differenced downwards (no clamping), and the map is still exact."""
    m, controls, sites, d = synth
    lin = FiniteDifferenceLinearizer(m, sites, controls, delta=0.3)
    work = mujoco.MjData(m)
    mujoco.mj_copyData(work, m, d)
    a0 = np.array([1.0, 0.0, 0.9, 0.5])
    amap = lin.linearize(work, a0)
    a = np.array([0.2, 0.7, 0.1, 1.0])
    q = steps.real_next(m, d, controls, a)
    assert steps.relative_error(amap.predict_qvel(a), q, amap.qvel0) < 1e-6


def test_peck_map_is_exact_at_the_linearisation_point_and_second_order_away(jaw, steps):
    """Re-linearised case: error of the predicted change relative to the change, for |da| = eps."""
    m, controls, sites, d, a0 = jaw
    lin = FiniteDifferenceLinearizer(m, sites, controls, delta=1e-4)
    work = mujoco.MjData(m)
    mujoco.mj_copyData(work, m, d)
    amap = lin.linearize(work, a0)
    np.testing.assert_allclose(amap.qvel0, steps.real_next(m, d, controls, a0), rtol=0, atol=1e-13)
    rng = np.random.default_rng(3)
    direction = rng.uniform(0, 1, controls.n)
    direction /= np.abs(direction).max()
    errs = {}
    for eps in (0.1, 0.01, 0.001):
        a = np.clip(a0 + eps * direction, 0, 1)
        errs[eps] = steps.relative_error(amap.predict_qvel(a), steps.real_next(m, d, controls, a), amap.qvel0)
    print("peck relative error of the predicted change", errs)
    # measured (mujoco 4.0.1): ~1e-1 at 0.1, ~1e-2 at 0.01, ~1e-3 at 0.001 -> error/change ~ eps
    assert errs[0.001] < 5e-3, errs
    assert errs[0.001] < 0.3 * errs[0.1], errs
