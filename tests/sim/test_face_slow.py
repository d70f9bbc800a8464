"""/u/ lip rounding on a model with the face (slow: the face flex has 8720 nodes).

Thesis §3.2.6 and Fig. 3.23: in /u/ the middle ring of orbicularis oris (OOM, 0.35) rounds the lips.
A sphincter that contracts shortens its own ring; the independent expectation checked here is that the
OOM fibre ring gets shorter and the mouth narrower (its left-right extent), while the face stays
stable with no inverted tet.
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


def test_vowel_u_rounds_the_lips(tmp_path):
    from converter.template import build_template

    template = build_template(["face"])
    folder = write_model_folder(template, tmp_path / "face")
    h = ModelHandle(load_model(folder), load_index(folder))
    h.model.opt.timestep = 0.01  # 40 steps; SNH + discrete is accurate to ~0.4 mm at 10 ms (benchmarks/forward.py --sweep)
    scenario = load_scenario(SCENARIOS / "vowel_u.toml")
    program = compile_program(scenario, h.index, h.actuator_id, h.model.nu)
    assert program.dropped == ["STY"]  # no tongue in this model
    traj = simulate(h, program)
    out = summary(h, traj, program)
    assert out["stable"]
    assert inverted_tets(h.model, traj.flexvert_xpos[-1]) == 0
    rest, end = _ring(template, h, traj.flexvert_xpos[0]), _ring(template, h, traj.flexvert_xpos[-1])
    length = [sum(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in ring) for ring in (rest, end)]
    width = [np.ptp(np.concatenate(ring)[:, 1]) for ring in (rest, end)]
    print(f"OOM ring length {length[0] * 1e3:.2f} -> {length[1] * 1e3:.2f} mm, "
          f"mouth width {width[0] * 1e3:.2f} -> {width[1] * 1e3:.2f} mm")
    # measured (mujoco 4.0.1): ring 149.1 -> 127.9 mm (-14 %), mouth width 42.13 -> 41.03 mm
    assert length[1] < 0.95 * length[0]
    assert width[1] < width[0] - 0.5e-3
