"""The QL2 larynx in MuJoCo: bodies and joints, tension-only ligaments, stability, muscle directions.

The per-group checks run on the rigid jaw-hyoid-larynx model (0.1-0.3 ms per step); the
jaw-hyoid-tongue-larynx preset is checked under gravity here and under every group in a slow test.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from converter.mjcf import muscles as mj_muscles

SETTLE = 0.4  # s
LEVEL = 0.2


def _compile(template, tmp_path):
    from converter.mjcf.export import _write_obj
    from converter.mjcf.writer import build_spec

    for part in template.rigid.values():
        _write_obj(tmp_path / f"{part.name}.obj", part.mesh.vertices, part.mesh.faces)
    spec, index = build_spec(template)
    spec.meshdir = str(tmp_path)
    return spec.compile(), index


@pytest.fixture(scope="module")
def rigid(tmp_path_factory):
    from converter.template import build_template

    t = build_template(["jaw_hyoid", "larynx"])
    m, index = _compile(t, tmp_path_factory.mktemp("larynx_rigid"))
    return t, m, index


@pytest.fixture(scope="module")
def preset(tmp_path_factory):
    from converter.template import build_template

    t = build_template("jaw_hyoid_tongue_larynx")
    m, index = _compile(t, tmp_path_factory.mktemp("larynx_preset"))
    return t, m, index


def _run(m, index, group: str | None = None, level: float = LEVEL, duration: float = SETTLE):
    """Simulate from rest under gravity (and ``group`` at ``level``); returns the data and the worst
    excursion (rad) of the cricothyroid hinge beyond its range over all steps. Every step's Newton
    solve must converge below the iteration cap."""
    d = mujoco.MjData(m)
    if group:
        for act, gain in index.exciters[group].items():
            d.ctrl[m.actuator(act).id] = level * gain
    j = m.joint("cricothyroid")
    lo, hi = m.jnt_range[j.id]
    worst = -np.inf
    for _ in range(int(round(duration / m.opt.timestep))):
        mujoco.mj_step(m, d)
        q = d.qpos[m.jnt_qposadr[j.id]]
        worst = max(worst, lo - q, q - hi)
        assert d.solver_niter[0] < m.opt.iterations, "a step at the solver's iteration cap"
    return d, worst


def _com(m, d, body: str) -> np.ndarray:
    return d.xipos[m.body(body).id].copy()


def _local(m, d, body: str, world: np.ndarray) -> np.ndarray:
    """World point -> ``body``'s frame."""
    b = m.body(body).id
    return d.xmat[b].reshape(3, 3).T @ (world - d.xpos[b])


@pytest.fixture(scope="module")
def rest(rigid):
    _, m, index = rigid
    return _run(m, index)[0]


def test_bodies_joints_and_ligament_tendons(rigid):
    t, m, index = rigid
    assert m.body("cricoid").parentid == m.body("thyroid").id
    assert m.body("arytenoid_L").parentid == m.body("cricoid").id
    assert m.body("thyroid").parentid == 0 and m.body("epiglottis").parentid == 0
    ct = m.joint("cricothyroid")
    assert ct.type == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[ct.id]
    np.testing.assert_allclose(m.jnt_range[ct.id], [-np.pi / 3, np.pi / 3])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.xanchor[ct.id], t.joints["cricoid"].origin, atol=1e-12)
    np.testing.assert_allclose(d.xaxis[ct.id], [0, 1, 0], atol=1e-12)
    assert index.joints["thyroid"] == ["thyroid_planar_x", "thyroid_planar_z", "thyroid_planar_rotation"]
    assert len(index.joints["arytenoid_R"]) == 6
    # mass properties as the template's
    for name in ("thyroid", "cricoid", "arytenoid_R", "epiglottis"):
        assert m.body_mass[m.body(name).id] == pytest.approx(t.rigid[name].mass)
    # ligaments: tension-only dead-band springs [eps, L], sites at the template's points
    eps = mj_muscles.SPRING_DEADBAND_LOW
    for name in ("VL_R", "TLL_L", "CTPL", "HLL_L"):
        lig = t.ligaments[name]
        k = m.tendon(name).id
        assert m.tendon_stiffness[k] == lig.stiffness and m.tendon_damping[k] == lig.damping
        np.testing.assert_allclose(m.tendon_lengthspring[k], [eps, max(lig.rest_length, eps)])
        assert d.ten_length[k] == pytest.approx(lig.rest_length, abs=1e-9)
    # the cricoarytenoid ligaments are the arytenoid joints' stiffness, not tendons
    assert index.ligaments["CAIL_L"].startswith("joint cricoarytenoid_L")
    with pytest.raises(KeyError):
        m.tendon("CAIL_L")
    stiff = [m.jnt_stiffness[m.joint(n).id] for n in index.joints["arytenoid_L"]]
    assert stiff[:3] == pytest.approx([250.0] * 3)  # five 50 N/m springs
    assert all(s > 0 for s in stiff[3:])


def test_arytenoid_bushing_is_the_linearised_ligaments(rigid):
    """The slides and hinges of a cricoarytenoid joint store, for a small motion, the energy of its
    five zero-length springs: 1/2 sum k |u + theta x r_i|^2 (rigid-body kinematics, to first order)."""
    from converter.mjcf.writer import spring_bushing

    t, m, index = rigid
    joint = t.joints["arytenoid_L"]
    b = spring_bushing(t, joint)
    # the springs' points (each pair coincident to 5 um; cartilage frames = world at rest)
    pts = np.array([0.5 * (t.ligaments[n].ends[0].local + t.ligaments[n].ends[1].local) for n in joint.springs])
    k = np.array([t.ligaments[n].stiffness for n in joint.springs])
    rng = np.random.default_rng(0)
    for _ in range(5):
        u, theta = rng.normal(scale=1e-4, size=3), rng.normal(scale=1e-3, size=3)
        springs = 0.5 * float((k * ((u + np.cross(theta, pts - b.centre)) ** 2).sum(axis=1)).sum())
        phi = b.axes.T @ theta
        bushing = 0.5 * b.k_linear * float(u @ u) + 0.5 * float((b.k_rotation * phi**2).sum())
        assert bushing == pytest.approx(springs, rel=1e-12)
    hinges = [m.joint(n).id for n in index.joints["arytenoid_L"][3:]]
    np.testing.assert_allclose(m.jnt_stiffness[hinges], b.k_rotation, rtol=1e-12)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.xanchor[hinges], np.repeat(b.centre[None], 3, axis=0), atol=1e-12)
    np.testing.assert_allclose(d.xaxis[hinges], b.axes.T, atol=1e-9)


def test_ligament_is_tension_only(rigid):
    from converter.mjcf.muscles import tendon_passive_force

    _, m, _ = rigid
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    k = m.tendon("VL_R").id
    L = m.tendon_lengthspring[k, 1]
    for length, expected in ((L - 1e-3, 0.0), (L + 1e-3, -m.tendon_stiffness[k] * 1e-3)):
        d.ten_length[k] = length
        d.ten_velocity[k] = 0.0
        assert tendon_passive_force(m, d)[k] == pytest.approx(expected, abs=1e-12)


def test_stable_under_gravity_and_settles(rigid, rest):
    _, m, index = rigid
    d0 = mujoco.MjData(m)
    mujoco.mj_forward(m, d0)
    d, worst = _run(m, index)
    assert np.isfinite(d.qpos).all() and worst <= 1e-9
    for body in ("thyroid", "cricoid", "arytenoid_L", "arytenoid_R", "epiglottis"):
        assert np.linalg.norm(_com(m, d, body) - _com(m, d0, body)) < 2e-3, body  # measured 0.6-1.4 mm
    assert np.abs(d.qvel).max() < 1e-2  # settled: 8e-4 at 0.4 s (period-2 ringing before the bushing)


LARYNX_GROUPS = ("CPR", "CPO", "CT", "IAT", "IAO", "IA", "TS", "TI", "TH", "TEG", "TV", "LC", "PCO", "StyP", "ST",
                 "SteH", "OH")


@pytest.mark.parametrize("group", LARYNX_GROUPS)
def test_each_group_alone_is_stable_and_shortens_its_muscles(rigid, rest, group):
    _, m, index = rigid
    d, worst = _run(m, index, group)
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    assert worst <= 1e-9, f"cricothyroid hinge {worst} rad beyond its range"
    acts = [m.actuator(a).id for a in index.exciters[group]]
    assert (d.actuator_length[acts] < rest.actuator_length[acts]).all()


def test_thyrohyoid_raises_the_thyroid_toward_the_hyoid(rigid, rest):
    _, m, index = rigid
    d, _ = _run(m, index, "TH")
    dz = _com(m, d, "thyroid")[2] - _com(m, rest, "thyroid")[2]
    gap = np.linalg.norm(_com(m, d, "thyroid") - _com(m, d, "hyoid"))
    gap0 = np.linalg.norm(_com(m, rest, "thyroid") - _com(m, rest, "hyoid"))
    assert dz > 5e-4 and gap < gap0 - 5e-4, (dz, gap0 - gap)


def test_cricothyroid_tilts_the_thyroid_forward(rigid, rest):
    t, m, index = rigid
    d, _ = _run(m, index, "CT")
    q = m.jnt_qposadr[m.joint("cricothyroid").id]
    assert d.qpos[q] > rest.qpos[q] + 0.05  # measured +0.17 rad: the cricoid arch up / the thyroid forward
    # the thyroid prominence (its most anterior vertex) moves forward and down relative to the cricoid
    v = t.rigid["thyroid"].mesh.vertices
    prominence = v[np.argmin(v[:, 0])]

    def in_cricoid(data):
        b = m.body("thyroid").id
        return _local(m, data, "cricoid", data.xmat[b].reshape(3, 3) @ prominence + data.xpos[b])

    delta = in_cricoid(d) - in_cricoid(rest)
    assert delta[2] < -1e-3 and delta[0] < 0, delta
    # and the cricothyroid space narrows: every CT fibre shortens
    for name in ("CPR_L", "CPR_R", "CPO_L", "CPO_R"):
        a = m.actuator(name).id
        assert d.actuator_length[a] < rest.actuator_length[a] - 5e-4


def test_preset_compiles_and_is_stable_under_gravity(preset):
    t, m, index = preset
    assert {"tongue", "thyroid"} <= set(index.flexes) | set(index.bodies)
    assert "SteH" in index.exciters and "GGP" in index.exciters
    d, worst = _run(m, index)
    assert np.isfinite(d.qpos).all() and worst <= 1e-9
    d0 = mujoco.MjData(m)
    mujoco.mj_forward(m, d0)
    for body in ("thyroid", "cricoid", "epiglottis"):
        assert np.linalg.norm(_com(m, d, body) - _com(m, d0, body)) < 3e-3, body


@pytest.mark.slow
@pytest.mark.parametrize("group", LARYNX_GROUPS)
def test_preset_each_group_alone_is_stable(preset, group):
    _, m, index = preset
    d, worst = _run(m, index, group)
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all() and worst <= 1e-9
