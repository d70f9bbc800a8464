"""Rigid parts, jaw/hyoid muscles, TMJ and spring against the oracle tables and the library notes."""

from __future__ import annotations

import numpy as np
import pytest

from converter.template.jaw_hyoid import PECK_PARAMETERS, apply, tmj_coefficients


def test_masses_and_coms_match_artisynth(jaw_hyoid, oracle):
    ref = oracle("rigid_body_inertia.json")
    for name in ("jaw", "hyoid"):
        part = jaw_hyoid.rigid[name]
        assert part.mass == pytest.approx(ref[name]["mass"], rel=1e-6)
        np.testing.assert_allclose(part.com, ref[name]["com"], atol=1e-8)
        np.testing.assert_allclose(part.inertia, ref[name]["inertia_com"], rtol=1e-4, atol=1e-11)
    assert jaw_hyoid.rigid["maxilla"].fixed and jaw_hyoid.rigid["cranium"].fixed
    assert not jaw_hyoid.rigid["jaw"].fixed


def test_jaw_rest_pose_uses_symmetric_mesh_reference(jaw_hyoid, oracle):
    ref = oracle("assembly_sym.json")["bodies"]["jaw"]
    np.testing.assert_allclose(jaw_hyoid.rigid["jaw"].pose, ref["T_rest"], atol=1e-9)
    np.testing.assert_allclose(jaw_hyoid.rigid["jaw"].named_poses["ip"], ref["other_poses"]["IP"], atol=1e-9)


def test_markers_match_oracle(jaw_hyoid, oracle):
    ref = oracle("jaw_markers_final.json")
    ours = {**jaw_hyoid.markers["jaw_hyoid"].markers, **jaw_hyoid.markers["muscle_points"].markers}
    assert len(ours) == len(ref) == 96
    worst = 0.0
    for name, r in ref.items():
        assert ours[name].part == r["body"], name
        worst = max(worst, float(np.abs(ours[name].local - r["final_m"]).max()))
    assert worst < 1e-6  # metres


def test_peck_parameters_match_oracle_and_disable_tongue_duplicates(jaw_hyoid, oracle):
    ref = {r["name"]: r for r in oracle("jaw_muscles_peck_sym.json")}
    jaw = {n: m for n, m in jaw_hyoid.muscles.items() if m.structure == "jaw"}
    assert len(jaw) == 28 == len(ref)
    for name, m in jaw.items():
        assert m.fmax == pytest.approx(ref[name]["fmax_N"], rel=1e-4)
        assert m.law.tendon_ratio == pytest.approx(ref[name]["tendon_ratio"])
        assert m.law.opt_length == pytest.approx(ref[name]["lopt_m"], abs=1e-6)
        assert m.law.max_length == pytest.approx(ref[name]["lmax_m"], abs=1e-6)
        assert m.law.passive_fraction == 0.015
    disabled = sorted(n for n, m in jaw.items() if not m.enabled)
    assert disabled == ["lam", "lgh", "lpm", "ram", "rgh", "rpm"]


def test_peck_fmax_agree_with_thesis_table_a1(jaw_hyoid):
    # Thesis Table A.1 (FRANK), N. AM is not listed there; GH is listed with the tongue (Table A.3).
    table_a1 = {"at": 158.0, "mt": 95.6, "pt": 75.6, "sm": 190.4, "dm": 81.6, "mp": 174.8, "sp": 28.67,
                "ip": 66.9, "ad": 40.0, "pd": 40.0, "pm": 35.4, "sh": 15.6}
    for m, f in table_a1.items():
        assert jaw_hyoid.muscles[f"r{m}"].fmax == pytest.approx(f, abs=0.01)


def test_left_right_muscles_mirror(jaw_hyoid):
    mirror = np.array([1.0, -1.0, 1.0])
    for m in PECK_PARAMETERS:
        left, right = jaw_hyoid.muscles[f"l{m}"], jaw_hyoid.muscles[f"r{m}"]
        for a, b in zip(left.fascicles[0], right.fascicles[0]):
            # projection onto the (not perfectly symmetric) smoothed meshes moves points by <= 0.3 mm
            assert np.abs(a.local - b.local * mirror).max() < 0.5e-3
        assert left.law.opt_length == pytest.approx(right.law.opt_length, abs=0.5e-3)


def test_exciter_groups(jaw_hyoid):
    ex = jaw_hyoid.exciters
    assert ex["bi_close"].targets == ["lclose", "rclose"]
    assert ex["lclose"].targets == ["lt", "lm", "lmp"]
    assert ex["lt"].targets == ["lat", "lmt", "lpt"]
    assert "bi_infrahyoid" not in ex  # its muscles were removed with the larynx
    assert all(f"bi_{m}" in ex for m in PECK_PARAMETERS)


def test_tmj_cubic_and_planes(jaw_hyoid):
    a1, a2, a3 = tmj_coefficients()
    # notes §5 (mm units): a1 -0.6981317, a2 0.0267330 1/mm, a3 -2.73134e-4 1/mm^2
    assert a1 == pytest.approx(-0.6981317, abs=1e-7)
    assert a2 == pytest.approx(26.7330, abs=1e-3)
    assert a3 == pytest.approx(-273.134, abs=1e-2)
    joint = jaw_hyoid.jaw_joint
    left = next(g for g in joint.guides if g.name == "LTMJ")
    np.testing.assert_allclose(left.origin, [0.136802, -0.048823, 0.131981], atol=2e-6)
    end = left.profile(np.array([0.012]))[0]
    np.testing.assert_allclose(end - left.origin, [-0.012, 0.0, -0.005], atol=1e-12)
    planes = {p.name: p for p in joint.planes}
    np.testing.assert_allclose(planes["LPOST"].normal, [-0.766, 0.0, -0.643], atol=1e-3)
    np.testing.assert_allclose(planes["LLTRL"].normal, [-0.0134, 0.9998, -0.0112], atol=1e-4)
    np.testing.assert_allclose(planes["RLTRL"].normal, [-0.0134, -0.9998, -0.0112], atol=1e-4)
    np.testing.assert_allclose(planes["LBITE"].normal, [0.0, -0.1392, -0.9903], atol=1e-4)
    np.testing.assert_allclose(planes["RBITE"].normal, [0.0, 0.1392, -0.9903], atol=1e-4)
    np.testing.assert_allclose(planes["LBITE"].origin, [0.08237, -0.02390, 0.10454], atol=1e-5)
    assert not planes["LMED"].enabled and not planes["RMED"].enabled
    # at IP every plane passes through its point; the rest-pose condyle lies on the guide (3 um)
    T_rest = jaw_hyoid.rigid["jaw"].pose
    p = apply(T_rest, left.point)
    s = left.origin[0] - p[0]
    assert abs(p[2] - left.profile(np.array([s]))[0][2]) < 1e-5


def test_hyoid_spring(jaw_hyoid):
    spring = jaw_hyoid.springs["hyoid_maxilla"]
    assert spring.stiffness == 1760.0
    assert spring.rot_stiffness == pytest.approx(0.04123, abs=2e-5)  # notes §5: 0.0412 N m/rad


def test_incisors_touch_at_ip(jaw_hyoid):
    import trimesh

    jaw, maxilla = jaw_hyoid.rigid["jaw"], jaw_hyoid.rigid["maxilla"]
    verts = apply(jaw.named_poses["ip"], jaw.mesh.vertices)
    tm = trimesh.Trimesh(maxilla.mesh.vertices, maxilla.mesh.faces, process=False)
    _, dist, _ = trimesh.proximity.closest_point(tm, verts[verts[:, 0] < 0.07])
    assert dist.min() < 2e-5  # notes §3.2: minimum distance 0.001 mm at IP
