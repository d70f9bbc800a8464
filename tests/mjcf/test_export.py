"""The exported model folder: layout, reload, names in model.json, exact attachments, rigid setup."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from converter.mjcf.export import binary_path, load_index, load_model, load_spec, write_model_folder


def test_folder_layout_and_reload(jht_folder):
    for name in ("model.xml", "scene.xml", "model.mjb", "model.json", "README.md", "assets/jaw.obj"):
        assert (jht_folder / name).is_file(), name
    exact = load_model(jht_folder)
    plain = mujoco.MjModel.from_xml_path(str(jht_folder / "model.xml"))
    binary = mujoco.MjModel.from_binary_path(str(jht_folder / "model.mjb"))
    meta = load_index(jht_folder)
    assert (plain.nq, plain.nv, plain.nu) == (exact.nq, exact.nv, exact.nu) == (meta["nq"], meta["nv"], meta["nu"])
    assert (binary.nq, binary.nv, binary.nu) == (exact.nq, exact.nv, exact.nu)
    scene = mujoco.MjModel.from_xml_path(str(jht_folder / "scene.xml"))
    assert scene.nu == exact.nu
    readme = (jht_folder / "README.md").read_text()
    assert "Buchaillard" in readme and "Badin" in readme


def test_load_model_reads_the_binary_only_while_it_matches_the_xml(jht_folder, tmp_path):
    import shutil

    assert binary_path(jht_folder) == jht_folder / "model.mjb"
    fast, from_xml = load_model(jht_folder), load_spec(jht_folder).compile()
    # Same model: the binary keeps full precision where MJCF keeps six significant digits.
    for field in ("body_mass", "body_pos", "dof_damping", "flex_vert", "site_pos", "actuator_gainprm",
                  "tendon_lengthspring", "actuator_lengthrange", "qpos0"):
        a, b = getattr(fast, field), getattr(from_xml, field)
        assert a.shape == b.shape and np.allclose(a, b, rtol=1e-5, atol=1e-9), field
    # The SNH material survives in the binary (its element data differ from the SVK of plain XML).
    plain = mujoco.MjModel.from_xml_path(str(jht_folder / "model.xml"))
    scale = np.abs(fast.flex_stiffness).max()  # 6-digit XML vertices perturb tiny elements by up to ~0.2 %
    assert np.allclose(fast.flex_stiffness, from_xml.flex_stiffness, rtol=5e-3, atol=1e-3 * scale)
    assert not np.allclose(fast.flex_stiffness, plain.flex_stiffness, rtol=1e-2, atol=1e-2 * scale)
    edited = tmp_path / "edited"
    shutil.copytree(jht_folder, edited)
    xml = edited / "model.xml"
    xml.write_text(xml.read_text().replace('<option timestep="0.005"', '<option timestep="0.002"'))
    assert binary_path(edited) is None  # a hand-edited model.xml wins over the stale binary
    assert load_model(edited).opt.timestep == pytest.approx(0.002)


def test_model_json_names_resolve(jht_folder):
    m = load_model(jht_folder)
    meta = load_index(jht_folder)
    for muscle in meta["muscles"].values():
        for a in muscle["actuators"]:
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) >= 0
        for t in muscle["tendons"]:
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, t) >= 0
    for group in meta["exciters"].values():
        for a in group:
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) >= 0
    for site in meta["markers"].values():
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    for site in meta["flexes"]["tongue"]["node_sites"].values():
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    assert set(meta["exciters"]["bi_ad"]) == {"lad", "rad"}
    assert len(meta["exciters"]["GGP"]) == 2 * 128  # one actuator per GGP fibre segment, both sides


def test_rest_state_matches_template(jht_folder, jht_template):
    m = load_model(jht_folder)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    tongue = jht_template.soft["tongue"]
    meta = load_index(jht_folder)
    verts = np.array(meta["flexes"]["tongue"]["vertex_nodes"])
    assert np.abs(d.flexvert_xpos - tongue.nodes[verts]).max() < 2e-6  # XML stores 6-9 digits
    jaw = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "jaw")
    T = jht_template.rigid["jaw"].pose
    np.testing.assert_allclose(d.xpos[jaw], T[:3, 3], atol=1e-6)
    assert m.body_mass[jaw] == pytest.approx(jht_template.rigid["jaw"].mass, rel=1e-5)


def _attached_vertices(m, d, meta, att, body: str):
    """(flex vertex positions, positions the attachment puts them at on ``body``) at d's qpos."""
    mujoco.mj_kinematics(m, d)
    mujoco.mj_flex(m, d)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    R, p = d.xmat[b].reshape(3, 3), d.xpos[b]
    verts = {n: i for i, n in enumerate(meta["flexes"]["tongue"]["vertex_nodes"])}
    return d.flexvert_xpos[[verts[int(n)] for n in att.nodes]], att.local @ R.T + p


def test_attached_vertices_move_exactly_with_the_jaw(jht_folder, jht_template):
    m = load_model(jht_folder)
    d = mujoco.MjData(m)
    meta = load_index(jht_folder)
    hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "jaw_hinge")
    d.qpos[m.jnt_qposadr[hinge]] = -0.2  # open the jaw by 0.2 rad
    att = jht_template.attachments["tongue_jaw"]
    got, world = _attached_vertices(m, d, meta, att, "jaw")
    assert np.abs(got - world).max() < 1e-6  # exact up to the 6 significant digits MJCF stores
    moved = np.linalg.norm(got - jht_template.soft["tongue"].nodes[att.nodes], axis=1)
    assert moved.min() > 1e-3  # they did move with the jaw


def test_attached_vertices_move_exactly_with_the_hyoid(jht_folder, jht_template):
    m = load_model(jht_folder)
    d = mujoco.MjData(m)
    meta = load_index(jht_folder)
    for name, value in (("hyoid_x", -0.004), ("hyoid_z", 0.003)):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        d.qpos[m.jnt_qposadr[j]] = value
    rot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hyoid_rotation")
    d.qpos[m.jnt_qposadr[rot]:m.jnt_qposadr[rot] + 4] = [np.cos(0.05), 0.0, np.sin(0.05), 0.0]
    att = jht_template.attachments["tongue_hyoid"]
    got, world = _attached_vertices(m, d, meta, att, "hyoid")
    assert np.abs(got - world).max() < 1e-6
    assert np.linalg.norm(got - jht_template.soft["tongue"].nodes[att.nodes], axis=1).min() > 1e-3


def test_tmj_equality_and_hyoid_spring(jht_folder, jht_template):
    m = load_model(jht_folder)
    meta = load_index(jht_folder)
    eq = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "tmj_guide")
    coef = m.eq_data[eq][:5]
    a1, a2, a3 = meta["tmj"]["guides"][0]["coefficients"]
    np.testing.assert_allclose(coef, [0, -a1, a2, -a3, 0], rtol=1e-5)
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hyoid_x")
    assert m.jnt_stiffness[j] == pytest.approx(1760.0)
    rot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hyoid_rotation")
    assert m.jnt_stiffness[rot] == pytest.approx(0.04123, rel=1e-3)


def test_rewrite_is_atomic(jht_template, tmp_path):
    """Rewriting a previous export replaces it atomically, including files only the old export had."""
    from converter.outdir import MARKER, read_marker
    from converter.template import build_template

    out = tmp_path / "model"
    small = build_template("jaw_hyoid")
    write_model_folder(small, out)
    (out / "assets" / "old_part.obj").write_text("frankmj wrote this once")
    marker = read_marker(out)
    marker["files"]["assets/old_part.obj"] = list(_stat(out / "assets" / "old_part.obj"))
    (out / MARKER).write_text(json.dumps(marker))  # as if an earlier export had written it
    write_model_folder(small, out)
    assert not (out / "assets" / "old_part.obj").exists() and (out / "model.xml").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["model"]  # no staging or old folder left
    meta = json.loads((out / "model.json").read_text())
    assert meta["template"] == "jaw_hyoid" and meta["nu"] == 28


def _stat(path):
    st = path.stat()
    return st.st_size, st.st_mtime_ns


def test_bite_stops_touch_only_their_own_side_and_are_open_at_rest(jht_folder, jht_template):
    """Each bite point meets only its own side's plane; at rest the jaw is open (no contact at all)."""
    m = load_model(jht_folder)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ncon == 0  # the rest state is in equilibrium: nothing pushes the jaw at t = 0
    jaw = jht_template.rigid["jaw"].pose
    for plane in (p for p in jht_template.jaw_joint.planes if "BITE" in p.name):
        n = plane.normal / np.linalg.norm(plane.normal)
        gap = n @ (jaw[:3, :3] @ plane.point + jaw[:3, 3] - plane.origin)  # template's signed distance
        own = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{plane.name.lower()}_{k}") for k in ("point", "plane")]
        assert mujoco.mj_geomDistance(m, d, *own, 0.05, None) == pytest.approx(gap, abs=1e-6)
        others = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE and g != own[1]]
        for g in others:  # the other side's plane does not collide with this point
            assert not (m.geom_contype[own[0]] & m.geom_conaffinity[g])
