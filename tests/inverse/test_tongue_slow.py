"""Full jaw-hyoid-tongue model (nv 2502, 1596 actuators): slow, run with ``-m slow``."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from converter.inverse.controls import build_control_map
from converter.inverse.linearize import AnalyticLinearizer, FiniteDifferenceLinearizer
from converter.inverse.targets import dorsum_sites
from converter.inverse.tracker import Tracker, TrackingConfig

pytestmark = pytest.mark.slow

TONGUE = ["GGP", "GGM", "GGA", "STY", "HG", "VERT", "TRANS", "SL"]


def test_dorsum_selection_is_reproducible(tongue_handle):
    h = tongue_handle
    a = dorsum_sites(h.model, h.index, 35)
    assert a == dorsum_sites(h.model, h.index, 35)
    assert len(set(a)) == 35 and all(s.startswith("tongue_n") for s in a)
    d = mujoco.MjData(h.model)
    mujoco.mj_kinematics(h.model, d)
    y = d.site_xpos[[h.site_id[s] for s in a], 1]
    assert np.abs(y).max() < 0.012  # within 12 mm of the mid-sagittal plane



def _ramped_state(m, controls):
    """The state after 30 steps of ramping to tongue 0.05 and jaw openers 0.1 (the jaw then rests on
    its posterior wall, so the constraint set stays put), and those activations."""
    d = mujoco.MjData(m)
    a_mid = np.full(controls.n, 0.05)
    a_mid[-2:] = 0.1
    for k in range(30):
        d.ctrl[:] = controls.ctrl(a_mid * min(1.0, k / 10))
        mujoco.mj_step(m, d)
    return d, a_mid


@pytest.mark.parametrize("derivative", ["fd", "analytic"])
def test_tongue_fibre_map_is_affine_on_the_full_model(tongue_handle, derivative):
    """Random tongue activations (jaw openers held at 0.1, so the jaw stays on its posterior wall and
    the constraint set does not change): the constant-force columns predict a real step to 1e-6,
    with the secant map and with the analytic one."""
    h = tongue_handle
    m = h.model
    controls = build_control_map(h.index, h.actuator_id, m.nu, TONGUE + ["bi_ad", "bi_pd"])
    sites = np.array([h.site_id[s] for s in ("tongue_n869", "tongue_n912", "tongue_n908")])
    d, a_mid = _ramped_state(m, controls)
    lin = FiniteDifferenceLinearizer(m, sites, controls, delta=1e-2) if derivative == "fd" \
        else AnalyticLinearizer(m, sites, controls)
    work = mujoco.MjData(m)
    mujoco.mj_copyData(work, m, d)
    amap = lin.linearize(work, a_mid)
    rng = np.random.default_rng(5)
    for _ in range(2):
        a = a_mid.copy()
        a[: len(TONGUE)] = rng.uniform(0, 0.3, len(TONGUE))
        e = mujoco.MjData(m)
        mujoco.mj_copyData(e, m, d)
        e.ctrl[:] = controls.ctrl(a)
        mujoco.mj_step(m, e)
        rel = np.linalg.norm(amap.predict_qvel(a) - e.qvel) / np.linalg.norm(e.qvel - amap.qvel0)
        print(f"full tongue, random tongue activations ({derivative}): relative error {rel:.1e}")
        assert rel < 1e-6, rel


def test_analytic_map_equals_finite_differences_on_the_full_model(tongue_handle):
    """Tongue fibre columns to 1e-8 relative; the Peck jaw-opener columns within their tangent error."""
    h = tongue_handle
    m = h.model
    controls = build_control_map(h.index, h.actuator_id, m.nu, TONGUE + ["bi_ad", "bi_pd"])
    sites = np.array([h.site_id[s] for s in ("tongue_n869", "tongue_n912", "marker_lowerincisor")])
    d, a_mid = _ramped_state(m, controls)
    maps = []
    for lin in (AnalyticLinearizer(m, sites, controls), FiniteDifferenceLinearizer(m, sites, controls, delta=1e-4)):
        work = mujoco.MjData(m)
        mujoco.mj_copyData(work, m, d)
        maps.append(lin.linearize(work, a_mid))
    an, fd = maps
    # both base points are MuJoCo's step; the analytic one starts at the presolved solution
    # (converter.inverse.presolve), so they agree to the solver's tolerance, not bit for bit
    np.testing.assert_allclose(an.qvel0, fd.qvel0, rtol=0, atol=1e-9 * np.abs(fd.qvel0).max())
    col = np.linalg.norm(an.B - fd.B, axis=0) / np.linalg.norm(fd.B, axis=0)
    print("analytic vs fd, relative error per column:", dict(zip(controls.names, col.round(6))))
    assert col[: len(TONGUE)].max() < 1e-8
    assert col[len(TONGUE):].max() < 2e-2


def test_random_tongue_program_is_recovered(tongue_handle, programs):
    h = tongue_handle
    m = h.model
    controls = build_control_map(h.index, h.actuator_id, m.nu, TONGUE + ["bi_ad"])
    names = dorsum_sites(m, h.index, 12) + ["marker_lowerincisor", "marker_ltmj", "marker_rtmj"]
    parts = ["tongue"] * 12 + ["jaw"] * 3
    sites = np.array([h.site_id[s] for s in names])
    prog = programs.random_program(controls.n, 0.06, np.random.default_rng(2), knots=0.02, high=0.2)
    targets, _ = programs.forward_targets(m, controls, prog, sites, names, parts, 0.06)
    res = Tracker(m, controls, sites, targets, TrackingConfig()).run()
    mean_mm = 1e3 * res.errors[1:].mean()
    print(f"full tongue random program: mean {mean_mm:.4f} mm, max {1e3 * res.errors.max():.4f} mm, "
          f"{res.timing.n_certified} of {res.timing.n_tracked} real steps certified at zero iterations")
    assert res.stable and mean_mm < 0.3
    # the presolve (converter.inverse.presolve) reaches MuJoCo's tolerance on the whole model
    assert res.timing.n_certified >= 0.9 * res.timing.n_tracked
