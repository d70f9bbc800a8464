"""/u/ lip rounding on a model with the face, and on the full template (slow: the face flex has 8720 nodes).

Thesis §3.2.6 and Fig. 3.23: in /u/ the middle ring of orbicularis oris (OOM, 0.35) rounds the lips.
A sphincter that contracts shortens its own ring; the independent expectation checked here is that the
OOM fibre ring gets shorter and the mouth narrower (its left-right extent), while the face stays
stable with no inverted tet. On the full template (tongue, soft palate and face together, nv 29442)
every step must also converge: no Newton solve stopped at the iteration cap, no arena overflow
(``mjWARN_CNSTRFULL``), at most 3 Newton iterations per step of /a/ (the fill-reducing dof order of
``converter.mjcf.dof_order``; in node-file order these steps overflowed and never converged).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from converter.mjcf.export import load_index, load_model, write_model_folder
from converter.sim.forward import ModelHandle, inverted_tets, simulate, summary
from converter.sim.scenario import compile_program, load_scenario

pytestmark = pytest.mark.slow

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def _ring(template, h: ModelHandle, xpos: np.ndarray) -> list[np.ndarray]:
    """World polylines of the OOM fascicles (anchors embedded in face elements) from vertex positions."""
    flex = h.index["flexes"]["face"]
    fid = h.flex_id("face")
    row = {int(n): int(h.model.flex_vertadr[fid]) + i for i, n in enumerate(flex["vertex_nodes"])}
    lines = []
    for name in ("OOM_L", "OOM_R"):
        for fascicle in template.muscles[name].fascicles:
            lines.append(np.array([a.weights @ xpos[[row[int(n)] for n in a.nodes]] for a in fascicle]))
    return lines


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    from converter.template import build_template

    out = {}
    for name, parts in (("face", ["face"]), ("frank", "frank")):
        template = build_template(parts)
        folder = write_model_folder(template, tmp_path_factory.mktemp("models") / name)
        out[name] = (template, folder)
    return out


@pytest.mark.parametrize("name", ["face", "frank"])
def test_vowel_u_rounds_the_lips(models, name):
    template, folder = models[name]
    h = ModelHandle(load_model(folder), load_index(folder))
    h.model.opt.timestep = 0.01  # 40 steps; SNH + discrete is accurate to ~0.4 mm at 10 ms (benchmarks/forward.py --sweep)
    scenario = load_scenario(SCENARIOS / "vowel_u.toml")
    program = compile_program(scenario, h.index, h.actuator_id, h.model.nu)
    assert program.dropped == (["STY"] if name == "face" else [])  # the face model has no tongue
    traj = simulate(h, program)
    out = summary(h, traj, program)
    assert out["stable"]
    assert out["steps_at_iteration_cap"] == 0
    assert out["warnings"].get("mjWARN_CNSTRFULL", 0) == 0
    assert inverted_tets(h.model, traj.flexvert_xpos[-1]) == 0
    rest, end = _ring(template, h, traj.flexvert_xpos[0]), _ring(template, h, traj.flexvert_xpos[-1])
    length = [sum(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in ring) for ring in (rest, end)]
    width = [np.ptp(np.concatenate(ring)[:, 1]) for ring in (rest, end)]
    print(f"{name}: OOM ring length {length[0] * 1e3:.2f} -> {length[1] * 1e3:.2f} mm, "
          f"mouth width {width[0] * 1e3:.2f} -> {width[1] * 1e3:.2f} mm")
    # measured (face model, mujoco 4.0.1): ring 149.1 -> 127.9 mm (-14 %), mouth width 42.13 -> 41.03 mm
    assert length[1] < 0.95 * length[0]
    assert width[1] < width[0] - 0.5e-3


def test_the_full_template_converges_in_a_few_newton_iterations(models):
    import mujoco

    _, folder = models["frank"]
    h = ModelHandle(load_model(folder), load_index(folder))
    m = h.model
    program = compile_program(load_scenario(SCENARIOS / "vowel_a.toml"), h.index, h.actuator_id, m.nu)
    d = mujoco.MjData(m)
    iterations = []
    for _ in range(20):
        d.ctrl[:] = program.controls(d.time + m.opt.timestep)
        mujoco.mj_step(m, d)
        iterations.append(int(d.solver_niter[0]))
    assert d.warning[mujoco.mjtWarning.mjWARN_CNSTRFULL].number == 0
    assert 1 <= max(iterations) <= 3, iterations
    assert np.isfinite(d.qpos).all()
