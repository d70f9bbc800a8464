"""The fill-reducing dof order of the flex vertex bodies (converter.mjcf.dof_order and the writer)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from converter.mjcf import dof_order
from converter.mjcf.writer import NODE_BODY, WriterOptions, build_spec

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_fill_counts_match_closed_forms():
    n = 7
    path = dof_order.coupling_graph(n, [np.array([[i, i + 1] for i in range(n - 1)])])
    assert dof_order.factor_nnz(path, np.arange(n)) == 2 * n - 1  # a path eliminated end to end: no fill
    star = dof_order.coupling_graph(n, [np.array([[0, k] for k in range(1, n)])])
    assert dof_order.factor_nnz(star, np.arange(n)) == n * (n + 1) // 2  # hub first: L is full
    assert dof_order.factor_nnz(star, np.r_[1:n, 0]) == 2 * n - 1  # hub last: no fill


@pytest.mark.parametrize("method", ["amd", "mmd"])
def test_orders_are_permutations_that_eliminate_the_hub_last(method):
    n = 9
    star = dof_order.coupling_graph(n, [np.array([[0, k, -1] for k in range(1, n)])])  # -1: not a node body
    order = dof_order.vertex_order(star, method, "elimination")
    assert sorted(order.body_order.tolist()) == list(range(n))
    assert order.body_order[-1] == 0
    assert order.factor_nnz == 2 * n - 1
    reversed_ = dof_order.vertex_order(star, method, "reversed")
    assert reversed_.body_order[0] == 0  # MuJoCo eliminates from the last dof: the hub goes first
    assert dof_order.vertex_order(star, "file").body_order.tolist() == list(range(n))


def test_a_hex_lattice_is_ordered_with_much_less_fill_than_layer_by_layer():
    # Banded elimination of a k^3 lattice fills ~k^2 per vertex (the bandwidth); a minimum-degree
    # order grows far slower (nested-dissection-like, O(n^4/3) overall).
    k = 10
    idx = np.arange(k**3).reshape(k, k, k)
    cells = [idx[i:i + 2, j:j + 2, l:l + 2].ravel() for i in range(k - 1) for j in range(k - 1) for l in range(k - 1)]
    lattice = dof_order.coupling_graph(k**3, [np.array(cells)])
    order = dof_order.vertex_order(lattice, "amd")
    assert order.factor_nnz_file_order > 0.5 * k**3 * k**2
    assert order.factor_nnz < 0.8 * order.factor_nnz_file_order  # 0.74 at k = 10, falling with k


def _compiled(template, method: str, assets: Path) -> tuple[mujoco.MjModel, dict]:
    spec, index = build_spec(template, WriterOptions(dof_order=method, contacts=False))
    spec.meshdir = str(assets)
    return spec.compile(), index.to_dict()


@pytest.fixture(scope="module")
def two_orders(jht_template, tmp_path_factory):
    assets = tmp_path_factory.mktemp("assets")
    for part in jht_template.rigid.values():
        with open(assets / f"{part.name}.obj", "w") as f:
            np.savetxt(f, part.mesh.vertices, fmt="v %.9g %.9g %.9g")
            np.savetxt(f, part.mesh.faces + 1, fmt="f %d %d %d")
    return {method: _compiled(jht_template, method, assets) for method in ("file", "amd")}


def test_node_bodies_are_a_permutation_with_stable_names(two_orders, jht_template):
    (m_file, i_file), (m_amd, i_amd) = two_orders["file"], two_orders["amd"]
    free = set(i_file["flexes"]["tongue"]["node_sites"])
    names = [mujoco.mj_id2name(m_amd, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m_amd.nbody)]
    order = [n for n in names if n.startswith("tongue_s")]
    assert sorted(order) == sorted(NODE_BODY.format(part="tongue", node=int(n)) for n in free)
    file_order = [n for n in (mujoco.mj_id2name(m_file, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m_file.nbody))
                  if n.startswith("tongue_s")]
    assert order != file_order
    assert i_amd["flexes"]["tongue"]["vertex_bodies"] == i_file["flexes"]["tongue"]["vertex_bodies"]
    assert (m_amd.nq, m_amd.nv, m_amd.nu) == (m_file.nq, m_file.nv, m_file.nu)
    summary = i_amd["dof_order"]
    assert summary["method"] == "amd" and summary["vertices"] == len(free)
    assert summary["node_graph_factor_nnz"] < 0.5 * summary["node_graph_factor_nnz_file_order"]


def test_the_same_model_in_both_orders_moves_the_same(two_orders):
    from converter.sim.scenario import compile_program, load_scenario

    scenario = load_scenario(SCENARIOS / "vowel_a.toml")
    ends = {}
    for method, (m, index) in two_orders.items():
        ids = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a): a for a in range(m.nu)}
        program = compile_program(scenario, index, ids, m.nu)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        rest = np.array(d.flexvert_xpos)
        iterations = []
        for _ in range(40):
            d.ctrl[:] = program.controls(d.time + m.opt.timestep)
            mujoco.mj_step(m, d)
            iterations.append(int(d.solver_niter[0]))
        assert max(iterations) <= 3
        assert d.warning[mujoco.mjtWarning.mjWARN_CNSTRFULL].number == 0
        ends[method] = np.array(d.flexvert_xpos)  # flex vertex order does not depend on the body order
        assert np.abs(ends[method] - rest).max() > 1e-3  # the /a/ ramp has moved the tongue (m)
    assert np.abs(ends["amd"] - ends["file"]).max() < 1e-7  # m: Newton's tolerance, not the order
