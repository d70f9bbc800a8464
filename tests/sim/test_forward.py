"""Forward runs: settling under gravity, the vowel /a/, scenario validation."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from converter.errors import InputError
from converter.mjcf.export import load_index, load_model
from converter.sim.forward import ModelHandle, inverted_tets, simulate, summary
from converter.sim.scenario import ActivationProgram, Protocol, compile_program, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="module")
def handle(jht_folder):
    return ModelHandle(load_model(jht_folder), load_index(jht_folder))


def test_settles_under_gravity_without_drift(handle):
    program = ActivationProgram(Protocol(0.0, 0.0, 0.5), np.zeros(handle.model.nu), {}, [])
    traj = simulate(handle, program)
    speed = np.linalg.norm(traj.flexvert_xpos[-1] - traj.flexvert_xpos[-2], axis=1) / handle.model.opt.timestep
    assert speed.max() < 2e-3  # m/s: at rest after 0.5 s
    sag = traj.flexvert_xpos[-1] - traj.flexvert_xpos[0]
    assert 0.5e-3 < np.abs(sag).max() < 10e-3  # it does sag, by millimetres
    assert inverted_tets(handle.model, traj.flexvert_xpos[-1]) == 0
    drift = np.linalg.norm(traj.flexvert_xpos[-1] - traj.flexvert_xpos[-11], axis=1).max()
    assert drift < 1e-4  # less than 0.1 mm over the last 50 ms


def test_vowel_a_opens_jaw_and_lowers_dorsum(handle):
    scenario = load_scenario(SCENARIOS / "vowel_a.toml")
    program = compile_program(scenario, handle.index, handle.actuator_id, handle.model.nu)
    assert program.dropped == ["SteH"]
    traj = simulate(handle, program)
    out = summary(handle, traj, program)
    assert out["stable"] and out["inverted_tets"] == 0
    assert out["incisor_displacement_m"][2] < -3e-3  # incisor moves down by more than 3 mm
    assert out["tongue_dorsum_displacement_m"][2] < -1e-3  # dorsum lowered
    assert out["condyle_guide_error_max_m"] < 0.5e-3
    assert out["steps_at_iteration_cap"] == 0


def test_steps_at_the_iteration_cap_are_counted(handle):
    """A cap the Newton solve cannot meet (one iteration where /a/ needs up to three) is reported;
    steps that met MuJoCo's stopping test within it are not."""
    scenario = load_scenario(SCENARIOS / "vowel_a.toml")
    program = compile_program(scenario, handle.index, handle.actuator_id, handle.model.nu)
    program = ActivationProgram(Protocol(0.0, 0.05, 0.1), program.target, program.used, program.dropped)
    m = handle.model
    saved = m.opt.iterations
    try:
        m.opt.iterations = 1
        capped = simulate(handle, program)
    finally:
        m.opt.iterations = saved
    n = len(capped.time) - 1
    assert 0 < capped.steps_at_iteration_cap <= n


def test_scenario_validation(tmp_path, handle):
    bad = tmp_path / "bad.toml"
    bad.write_text("[activations]\nGGX = 0.1\n")
    with pytest.raises(InputError, match="GGX"):
        compile_program(load_scenario(bad), handle.index, handle.actuator_id, handle.model.nu)
    bad.write_text("[activations]\nGGP = 1.5\n")
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        load_scenario(bad)
    bad.write_text("[protocol]\nsettle = 0.3\nramp_end = 0.1\n")
    with pytest.raises(InputError, match="settle"):
        load_scenario(bad)
    with pytest.raises(InputError, match="not found"):
        load_scenario(tmp_path / "missing.toml")


def test_protocol_ramp():
    p = Protocol(0.1, 0.3, 0.4)
    assert p.scale(0.05) == 0.0 and p.scale(0.2) == pytest.approx(0.5) and p.scale(0.35) == 1.0


def test_vowel_u_retracts_the_tongue(handle):
    scenario = load_scenario(SCENARIOS / "vowel_u.toml")
    program = compile_program(scenario, handle.index, handle.actuator_id, handle.model.nu)
    assert program.dropped == ["OOM"]  # the lips belong to the face, absent from this model
    out = summary(handle, simulate(handle, program), program)
    assert out["stable"] and out["inverted_tets"] == 0
    assert out["tongue_dorsum_displacement_m"][0] > 2e-3  # styloglossus pulls the dorsum back (+x)


def test_recorded_positions_match_recorded_qpos(handle):
    program = ActivationProgram(Protocol(0.0, 0.05, 0.05), np.zeros(handle.model.nu), {}, [])
    traj = simulate(handle, program)
    m, d = handle.model, mujoco.MjData(handle.model)
    d.qpos[:] = traj.qpos[-1]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_flex(m, d)
    np.testing.assert_allclose(traj.site_xpos[-1], d.site_xpos, atol=1e-12)
    np.testing.assert_allclose(traj.flexvert_xpos[-1], d.flexvert_xpos, atol=1e-12)


def test_vowel_i_raises_and_fronts_the_dorsum_behind_the_teeth(handle):
    scenario = load_scenario(SCENARIOS / "vowel_i.toml")
    program = compile_program(scenario, handle.index, handle.actuator_id, handle.model.nu)
    out = summary(handle, simulate(handle, program), program)
    assert out["stable"] and out["inverted_tets"] == 0
    dx, _, dz = out["tongue_dorsum_displacement_m"]
    assert dx < -3e-3 and dz > 0.0  # GGP pulls the tongue body forward (-x) and the dorsum rises


def test_iteration_cap_leaves_the_step_unchanged(handle):
    """The writer caps opt.iterations (NEWTON_ITERATIONS) because the TMJ equality makes every step a
    Newton solve; 30 steps of /a/ with MuJoCo's default cap of 100 must give the same state."""
    from converter.mjcf.writer import NEWTON_ITERATIONS

    m = handle.model
    assert m.opt.iterations == NEWTON_ITERATIONS and m.neq >= 1
    program = compile_program(load_scenario(SCENARIOS / "vowel_a.toml"), handle.index, handle.actuator_id, m.nu)
    states = []
    for cap in (NEWTON_ITERATIONS, 100):
        m.opt.iterations = cap
        try:
            d = mujoco.MjData(m)
            niter = 0
            for _ in range(30):
                d.ctrl[:] = program.controls(d.time + m.opt.timestep)
                mujoco.mj_step(m, d)
                assert d.nefc > 0  # the guide row at least: the step is Newton's, not the smooth CG's
                niter = max(niter, int(d.solver_niter[0]))
            states.append(d.qpos.copy())
        finally:
            m.opt.iterations = NEWTON_ITERATIONS
        assert niter < NEWTON_ITERATIONS  # Newton converged well inside the cap
    assert np.abs(states[0] - states[1]).max() < 1e-9  # m (and rad)
