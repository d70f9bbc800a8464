"""The tongue FEM, its muscles, exciters and attachments against the oracle and the notes."""

from __future__ import annotations

import numpy as np
import pytest

from converter.template.jaw_hyoid import apply


@pytest.fixture(scope="module")
def tongue(jaw_hyoid_tongue):
    return jaw_hyoid_tongue.soft["tongue"]


def test_counts_units_and_rest_posture(tongue, oracle):
    ref = oracle("assembly_sym.json")["tongue"]
    assert tongue.n_nodes == 948 and tongue.n_elements == 740
    np.testing.assert_allclose(tongue.nodes, ref["rest_nodes_m"], atol=1e-12)
    np.testing.assert_array_equal(tongue.cells["hex"], ref["hexes_ansys_order"])
    extent = np.ptp(tongue.nodes[:946], axis=0)
    assert 0.06 < extent[0] < 0.08  # metres, not mm
    assert tongue.material.c10 == 1037.0 and tongue.material.c20 == 486.0
    assert tongue.material.bulk_modulus == pytest.approx(10 * 1037.0)
    assert tongue.material.density == 1040.0


def test_attachments_are_exact(jaw_hyoid_tongue, tongue, oracle):
    ref = oracle("assembly_sym.json")["tongue"]
    att = jaw_hyoid_tongue.attachments
    assert len(att["tongue_jaw"].nodes) == 59 and len(att["tongue_hyoid"].nodes) == 56
    np.testing.assert_array_equal(att["tongue_jaw"].nodes, ref["jaw_attached"])
    np.testing.assert_array_equal(att["tongue_hyoid"].nodes, ref["hyoid_attached"])
    np.testing.assert_allclose(att["tongue_jaw"].local, ref["jaw_attached_local"], atol=1e-12)
    for name, body in (("tongue_jaw", "jaw"), ("tongue_hyoid", "hyoid")):
        a = att[name]
        world = apply(jaw_hyoid_tongue.rigid[body].pose, a.local)
        assert np.abs(world - tongue.nodes[a.nodes]).max() < 1e-9  # attached nodes sit exactly on their bone
    np.testing.assert_array_equal(att["tongue_styloid"].nodes, [946, 947])
    assert tongue.nodes[947, 1] < 0 < tongue.nodes[946, 1]  # 947 is the left styloid


def test_hyoid_rest_pose_matches_oracle(jaw_hyoid_tongue, oracle):
    ref = oracle("rigid_body_inertia.json")["hyoid_rest_T"]
    np.testing.assert_allclose(jaw_hyoid_tongue.rigid["hyoid"].pose, ref, atol=1e-6)


def _segments(muscle):
    return [(f[k].node, f[k + 1].node) for f in muscle.fascicles for k in range(len(f) - 1)]


def test_bundles_and_segment_forces_match_oracle(jaw_hyoid_tongue, oracle):
    ref = {b["name"]: b for b in oracle("tongue_muscles.json")["bundles"]}
    tongue_muscles = {n: m for n, m in jaw_hyoid_tongue.muscles.items() if m.structure == "tongue"}
    for name, b in ref.items():
        base, _, side = name.partition("_")
        parts = [m for n, m in tongue_muscles.items() if n == name or (n.startswith(base) and n.endswith("_" + side) and n[len(base)] in "AMP")]
        segs = {s: f for m in parts for s, f in zip(_segments(m), np.concatenate(m.segment_fmax))}
        ref_segs = {tuple(s): f for s, f in zip(b["fibres"], b["fibre_max_force_N"])}
        assert set(segs) == set(ref_segs), name
        for s, f in ref_segs.items():
            assert segs[s] == pytest.approx(f, rel=1e-6), (name, s)
        elems = np.unique(np.concatenate([m.elements[1] for m in parts])) if base in ("TRANS", "VERT") else parts[0].elements[1]
        assert set(elems.tolist()) <= set(b["elems"])


def test_split_bundles_and_exciters(jaw_hyoid_tongue):
    m, ex = jaw_hyoid_tongue.muscles, jaw_hyoid_tongue.exciters
    for base in ("TRANS", "VERT"):
        for s in "AMP":
            for side in "LR":
                assert m[f"{base}{s}_{side}"].n_segments > 0
        assert ex[base].targets == [f"{base}_L", f"{base}_R"]
    for g in ("GGP", "GGM", "GGA", "STY", "GH", "MH", "HG", "IL"):
        assert ex[g].targets == [f"{g}_L", f"{g}_R"]
    assert m["SL"].side == "mid"


def test_left_right_bundles_mirror(jaw_hyoid_tongue, tongue):
    mirror = np.array([1.0, -1.0, 1.0])
    nodes = tongue.configurations["tongue.node"]
    tree_pts = nodes * mirror
    for name, mus in jaw_hyoid_tongue.muscles.items():
        if mus.structure != "tongue" or not name.endswith("_L"):
            continue
        right = jaw_hyoid_tongue.muscles[name[:-2] + "_R"]
        assert right.n_segments == mus.n_segments
        lpts = np.array([nodes[a.node] for f in mus.fascicles for a in f])
        rpts = np.array([tree_pts[a.node] for f in right.fascicles for a in f])
        # the source mesh is symmetric: every left fibre node has a mirrored right twin
        d = np.linalg.norm(lpts[:, None, :] - rpts[None, :, :], axis=2).min(axis=1)
        assert d.max() < 1e-5, name  # tongue.node is mirror-symmetric to ~4 um (HG_L)
        assert sum(f.sum() for f in right.segment_fmax) == pytest.approx(sum(f.sum() for f in mus.segment_fmax), rel=1e-4)  # the source mesh is symmetric to ~4 um only (notes §7.4: 84.88 vs 84.87 N)
