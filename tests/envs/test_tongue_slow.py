"""Smoke tests on the jaw-hyoid-tongue model (1053-node flex, 1596 actuators; ~30 ms per step)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from converter import envs

pytestmark = pytest.mark.slow


def test_physics_is_the_compiled_snh_model(tongue_dir):
    """Both sources give the SNH material of model.mjb, never model.xml's plain SVK."""
    mjb = mujoco.MjModel.from_binary_path(str(tongue_dir / "model.mjb"))
    svk = mujoco.MjModel.from_xml_path(str(tongue_dir / "model.xml"))
    ref = np.abs(mjb.flex_stiffness).max()
    auto = envs.Physics.from_folder(tongue_dir)
    xml = envs.Physics.from_folder(tongue_dir, source="xml")
    np.testing.assert_array_equal(auto.model.ptr.flex_stiffness, mjb.flex_stiffness)  # auto = model.mjb
    assert np.abs(xml.model.ptr.flex_stiffness - mjb.flex_stiffness).max() < 1e-2 * ref  # MJCF rounding
    assert np.abs(svk.flex_stiffness - mjb.flex_stiffness).max() > 0.1 * ref  # a different material
    for phys in (auto, xml):
        assert phys.named.data.site_xpos["tongue_n869"].shape == (3,)


@pytest.mark.parametrize("task", ["protrude", "posture"])
def test_tongue_tasks_step(tongue_dir, task):
    env = envs.load(tongue_dir, task, {"controls": "exciters", "bilateral": True})
    ts = env.reset()
    assert ts.observation["muscle_length"].shape == (51,)
    if task == "protrude":
        assert len(env.task.marker_names) == 9 and envs.episode_steps(env) == 40
        rise = env.task.palate_targets[:, 2] - ts.observation["markers"][3:, 2]
        assert np.all(rise > 0.003) and np.all(rise < 0.05)  # 3-50 mm below the hard palate
    for _ in range(5):
        ts = env.step(np.full(env.action_spec().shape, 0.05))
        assert np.isfinite(ts.observation["markers"]).all() and 0 <= ts.reward <= 1


def test_inverse_policy_protrudes_the_tongue(tongue_dir):
    """§5.2.1 on the template: the tracking QP raises the tongue to the palate (~45 s)."""
    from converter.envs.policies import InversePolicy, ZeroPolicy
    from converter.envs.rollout import run_episode

    env = envs.load(tongue_dir, "protrude", {"controls": "exciters", "bilateral": True})
    zero = run_episode(env, ZeroPolicy(), seed=0)
    inv = run_episode(env, InversePolicy(), seed=0)
    assert inv["diverged"] is None
    assert inv["return"] > zero["return"] + 10
    assert inv["mean_marker_error_m"] < 0.5 * zero["mean_marker_error_m"]
