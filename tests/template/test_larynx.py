"""The QL2 larynx in the template: where the cartilages land, exact attachments, laws, joints, report.

Expectations are typed from the library notes (§5.2: the QL2 -> Badin map and the cartilage boxes)
and read from ``tissues.csv`` with the csv module here, independently of frankmj's reader.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from converter.data import fetch
from converter.template.model import BodyPoint, WorldPoint

TISSUES = "larynx_QL2/data/larynx_QL2/tissues.csv"

# NOTES-other-components.md §5.2, Badin frame, m (rounded to 1 mm there)
NOTES_BOXES = {
    "thyroid": {"x": (0.105, 0.140), "z": (0.014, 0.056)},
    "cricoid": {"x": (0.114, 0.141), "z": (0.006, 0.031)},
    "arytenoid_L": {"z": (0.025, 0.043)},
    "arytenoid_R": {"z": (0.025, 0.043)},
    "epiglottis": {"z": (0.042, 0.076)},
}
MM = 1e-3


def notes_map(p) -> np.ndarray:
    """x_B = z + 0.1322376, y_B = x, z_B = y + 0.0248916 (notes §5.2)."""
    p = np.asarray(p, float)
    return np.array([p[2] + 0.1322376, p[0], p[1] + 0.0248916])


@pytest.fixture(scope="module")
def jhtl():
    from converter.template import build_template

    return build_template("jaw_hyoid_tongue_larynx")


@pytest.fixture(scope="module")
def rows():
    with open(fetch(TISSUES), newline="") as f:
        return [[c.strip() for c in r] for r in csv.reader(f) if r]


def _world(t, anchor) -> np.ndarray:
    if isinstance(anchor, WorldPoint):
        return anchor.position
    pose = t.rigid[anchor.part].pose
    return pose[:3, :3] @ anchor.local + pose[:3, 3]


def _row(rows, kind, name, side):
    hits = [r for r in rows if r[0] == kind and r[1] == name and r[2] == side]
    assert len(hits) == 1, (kind, name, side)
    r = hits[0]
    n = int(r[5])
    pts = np.array([float(v) for v in r[6:6 + 3 * n]]).reshape(n, 3)
    return r, pts, [float(v) for v in r[6 + 3 * n:] if v]


def test_cartilages_land_in_the_badin_frame_where_the_notes_put_them(jhtl):
    for name, box in NOTES_BOXES.items():
        v = jhtl.rigid[name].mesh.vertices
        for axis, (lo, hi) in box.items():
            k = "xyz".index(axis)
            assert lo - 0.6 * MM <= v[:, k].min() <= lo + 0.6 * MM, (name, axis, v[:, k].min())
            assert hi - 0.6 * MM <= v[:, k].max() <= hi + 0.6 * MM, (name, axis, v[:, k].max())
    # left is -y, the thyroid is symmetric about the mid-sagittal plane
    assert jhtl.rigid["arytenoid_L"].com[1] < -0.004 < 0.004 < jhtl.rigid["arytenoid_R"].com[1]
    assert abs(jhtl.rigid["thyroid"].com[1]) < 1e-6
    # the thyroid hangs below the hyoid, the cricoid below the thyroid's centre, both in front of the spine
    hyoid_z = (jhtl.rigid["hyoid"].pose[:3, :3] @ jhtl.rigid["hyoid"].com + jhtl.rigid["hyoid"].pose[:3, 3])[2]
    assert jhtl.rigid["cricoid"].com[2] < jhtl.rigid["thyroid"].com[2] < hyoid_z


def test_parts_masses_provenance_and_fixed_cuneiforms(jhtl):
    for name in ("thyroid", "cricoid", "arytenoid_L", "arytenoid_R", "epiglottis", "cuneiform_L", "cuneiform_R"):
        p = jhtl.rigid[name]
        assert p.provenance.sources == (f"larynx_QL2/data/larynx_QL2/{name}.obj",)
        np.testing.assert_array_equal(p.pose, np.eye(4))
        assert p.density == 1900.0
        assert np.linalg.det(p.provenance.matrix[:3, :3]) == pytest.approx(1.0)
    # masses of QL2's meshes at 1900 kg/m^3 (the thyroid is 12.4 g: its open mesh, as in ArtiSynth)
    assert jhtl.rigid["thyroid"].mass == pytest.approx(12.4e-3, rel=0.01)
    assert jhtl.rigid["cricoid"].mass == pytest.approx(8.21e-3, rel=0.01)
    assert jhtl.rigid["arytenoid_L"].mass == pytest.approx(jhtl.rigid["arytenoid_R"].mass, rel=1e-9)
    assert jhtl.rigid["cuneiform_L"].fixed and not jhtl.rigid["epiglottis"].fixed


def test_muscle_attachments_are_the_mapped_tissue_points_and_the_law_is_ql2s(jhtl, rows):
    cases = {("cricothyroid (pars recta)", "right"): "CPR_R", ("thyrohyoid (superior fibers)", "left"): "TS_L",
             ("sternohyoid", "right"): "SteH_R", ("posterior cricoarytenoid (oblique fibers)", "left"): "PCO_L",
             ("interarytenoid (superior transverse)", ""): "IAT_sup", ("omohyoid", "right"): "OH_R"}
    for (name, side), ours in cases.items():
        r, pts, params = _row(rows, "muscle", name, side)
        m = jhtl.muscles[ours]
        chain = m.fascicles[0]
        assert [a.part if isinstance(a, BodyPoint) else "anchor" for a in (chain[0], chain[-1])] == [r[3], r[4]]
        for a, p in zip(chain, pts):
            np.testing.assert_allclose(_world(jhtl, a), notes_map(p), atol=1e-12)
        l0 = float(np.linalg.norm(np.diff([notes_map(p) for p in pts], axis=0), axis=1).sum())
        damping, passive, tendon_ratio, scaling = params
        assert m.law.opt_length == pytest.approx(l0, rel=1e-12)
        assert m.law.max_length == pytest.approx(1.2 * l0, rel=1e-12)
        assert (m.law.passive_fraction, m.law.tendon_ratio) == (passive, tendon_ratio)
        assert m.fmax == pytest.approx(scaling**2) and m.law.damping == pytest.approx(scaling * damping)
        assert m.structure == "larynx" and m.side == {"left": "left", "right": "right", "": "mid"}[side]
    # the omohyoid's intermediate point is fixed in space; the sternal ends too
    assert isinstance(jhtl.muscles["OH_R"].fascicles[0][1], WorldPoint)
    assert isinstance(jhtl.muscles["SteH_R"].fascicles[0][0], WorldPoint)


def test_ligaments_and_the_hyoid_larynx_coupling(jhtl, rows):
    for name, side, ours in (("lateral thyrohyoid ligament", "right", "TLL_R"), ("vocal ligament", "left", "VL_L"),
                             ("cricotracheal ligament posterior", "", "CTPL"),
                             ("thyrohyoid membrane anterosuperior 2", "left", "TAM2_L")):
        r, pts, params = _row(rows, "ligament", name, side)
        lig = jhtl.ligaments[ours]
        for a, p in zip(lig.ends, pts):
            np.testing.assert_allclose(_world(jhtl, a), notes_map(p), atol=1e-12)
        assert (lig.stiffness, lig.damping) == (params[0], params[1])
        rest = 0.0 if params[2] == 0 else float(np.linalg.norm(notes_map(pts[1]) - notes_map(pts[0])))
        assert lig.rest_length == pytest.approx(rest, abs=1e-15)
    # the thyrohyoid membrane and muscles hang the thyroid on the template's hyoid (at its rest pose)
    coupling = [n for n, lig in jhtl.ligaments.items()
                if {a.part for a in lig.ends if isinstance(a, BodyPoint)} == {"hyoid", "thyroid"}]
    assert sorted({n.split("_")[0] for n in coupling}) == ["TAM1", "TAM2", "TLL", "TML", "TPM1", "TPM2"]
    assert {a.part for a in jhtl.muscles["TI_R"].fascicles[0]} == {"thyroid", "hyoid"}
    # every cricoarytenoid ligament is a zero-length spring between coincident points
    for side in "LR":
        ca = [jhtl.ligaments[f"CA{k}L_{side}"] for k in "IMLAP"]
        for lig in ca:
            assert lig.rest_length < 1e-5 and np.linalg.norm(_world(jhtl, lig.ends[0]) - _world(jhtl, lig.ends[1])) < 1e-5


def test_joints(jhtl):
    ct = jhtl.joints["cricoid"]
    assert (ct.kind, ct.parent) == ("hinge", "thyroid")
    # the line through the cricothyroid joints of tissues.csv: (+-0.0065..0.0165, -0.008642, 0.0025) in QL2
    np.testing.assert_allclose(ct.origin, [0.0025 + 0.1322376, 0.0, -0.008642 + 0.0248916], atol=1e-12)
    np.testing.assert_allclose(ct.axis, [0.0, 1.0, 0.0], atol=1e-12)
    assert ct.range == pytest.approx((-np.pi / 3, np.pi / 3))
    assert (jhtl.joints["thyroid"].kind, jhtl.joints["epiglottis"].kind) == ("planar", "planar")
    for side in "LR":
        j = jhtl.joints[f"arytenoid_{side}"]
        assert (j.kind, j.parent) == ("free", "cricoid")
        assert sorted(j.springs) == sorted(f"CA{k}L_{side}" for k in "IMLAP")
    assert "cuneiform_L" not in jhtl.joints


def test_exciters_named_as_thesis_table_a6(jhtl):
    for g in ("CPR", "CPO", "IAT", "IAO", "TS", "TI", "TV", "LC", "PCO", "ST", "SteH", "CT", "TH", "IA"):
        assert g in jhtl.exciters and jhtl.exciters[g].structure == "larynx", g
    assert jhtl.exciters["SteH"].targets == ["SteH_R", "SteH_L"]
    assert jhtl.exciters["IAT"].targets == ["IAT_inf", "IAT_sup"]


def test_report_lists_the_larynx_beside_tables_a6_a7(jhtl):
    from converter.template.report import format_report, template_report

    r = template_report(jhtl)
    json.dumps(r)
    for name in ("thyroid", "cricoid", "arytenoid_L", "epiglottis", "cuneiform_R"):
        assert r["rigid"][name]["mass_kg"] > 0
    lar = r["larynx_vs_thesis_tables_a6_a7"]
    assert lar["muscles"]["TI"]["ours"][1] == pytest.approx(lar["muscles"]["TI"]["thesis"][1], abs=0.01)  # 2.66 cm
    assert lar["muscles"]["SteH"]["ours"][1] == pytest.approx(10.32, abs=0.01)
    assert "TE" in lar["absent_muscles"] and lar["ligaments"]["VL"]["stiffness_N_per_m"] == [100.0, 100.0]
    assert r["joints"]["cricothyroid"]["range_deg"] == [-60.0, 60.0]
    assert lar["summary"] == {"cartilages": 7, "dynamic": 5, "mass_kg": pytest.approx(23.9e-3, rel=0.01), "muscles": 28,
                              "ligaments": 34, "joints": 5}
    text = format_report(r)
    assert "thesis Table A.6" in text and "cricoid hinge on thyroid" in text


def test_existing_presets_do_not_change():
    from converter.template import PRESETS

    assert PRESETS["frank"] == ("jaw_hyoid", "tongue", "soft_palate", "face", "airway")
    assert PRESETS["jaw_hyoid_tongue"] == ("jaw_hyoid", "tongue")
    assert PRESETS["jaw_hyoid_tongue_larynx"] == ("jaw_hyoid", "tongue", "larynx")
