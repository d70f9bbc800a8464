"""Soft palate (adjustV1 + landmarks_v4): mesh, material, muscles, attachments, exciters."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from converter.data import fetch
from converter.quality import element_quality, mesh_quality
from converter.geometry import closest_points_on_mesh
from converter.io.ansys import read_ansys_mesh
from converter.io.surface import read_surface
from converter.template import palate
from converter.template.model import EmbeddedPoint, NodePoint, SoftPart, Template, WorldPoint, Material, Provenance

pytestmark = pytest.mark.skipif(not os.environ.get("FRANKMJ_ARTISYNTH_DIR"), reason="needs the local ArtiSynth library")


@pytest.fixture(scope="module")
def tpl() -> Template:
    return palate.build_soft_palate()


@pytest.fixture(scope="module")
def part(tpl: Template) -> SoftPart:
    return tpl.soft["soft_palate"]


def test_mesh_counts_units_frame(part: SoftPart) -> None:
    # notes §2.2: adjustV1 = 1309 nodes, 4119 tets, bbox ~ softPalate_v2_smoothed x[93,145] y[-32,26] z[82,163] mm
    assert part.n_nodes == 1309 and part.cells["tet"].shape == (4119, 4)
    lo, hi = part.nodes.min(0) * 1e3, part.nodes.max(0) * 1e3
    assert np.allclose(lo, [93, -32, 82], atol=1.0) and np.allclose(hi, [145, 26, 163], atol=1.0)
    assert part.provenance.source_units == "mm" and palate.MESH_NODE in part.provenance.sources


def test_orientation_handling(part: SoftPart) -> None:
    q = element_quality(part.nodes, part.cells["tet"], "tet")
    flat = part.element_sets["degenerate_source"][1]
    folded = part.element_sets["folded_source"][1]
    ok = np.setdiff1d(np.arange(len(q.volume)), flat)
    assert (q.volume[ok] > 0).all()
    # the flipped tets were negative as stored
    raw = read_ansys_mesh(fetch(palate.MESH_NODE), fetch(palate.MESH_ELEM))
    stored = raw.cells["tet"]
    vs = element_quality(raw.nodes * 1e-3, stored, "tet").volume
    assert (vs[folded] < 0).all() and ((vs < 0).sum() == len(folded))
    assert np.array_equal(part.cells["tet"][folded], stored[folded][:, [0, 2, 1, 3]])  # nodes 1 <-> 2
    keep = np.setdiff1d(np.arange(len(stored)), folded)
    assert np.array_equal(part.cells["tet"][keep], stored[keep])
    rep = mesh_quality(part.nodes, part.cells)
    assert rep.n_inverted == len(flat)
    assert "folded" in part.inverted_handling


def test_material_table_2_2(part: SoftPart) -> None:
    m = part.material
    assert (m.kind, m.young, m.poisson, m.density) == ("linear", 500.0, 0.4995, 1040.0)
    alt = palate.build_soft_palate(material="artisynth").soft["soft_palate"].material
    assert (alt.young, alt.poisson) == (15000.0, 0.49)
    with pytest.raises(ValueError):
        palate.build_soft_palate(material="rubber")


def test_muscles_table_a4(tpl: Template) -> None:
    names = {f"{a}_{s}" for a in ("LVP", "MU", "PGA", "PGP", "PP", "TVP") for s in "LR"}
    assert set(tpl.muscles) == names
    fmax = {"LVP": 10.8, "MU": 5.56, "PGA": 3.22, "PGP": 3.22, "PP": 12.8, "TVP": 4.71}
    for m in tpl.muscles.values():
        abbr = m.name[:-2]
        assert m.fmax == fmax[abbr] and m.structure == "soft_palate"
        assert m.law is not None and m.law.passive_fraction == 0.5 and m.law.tendon_ratio == 0.0
        assert m.law.max_length == pytest.approx(2.0 * m.law.opt_length)
        # parallel fascicles share Fmax; every segment of a fascicle carries its share
        assert sum(float(s[0]) for s in m.segment_fmax) == pytest.approx(m.fmax)
        assert [len(s) for s in m.segment_fmax] == [len(f) - 1 for f in m.fascicles]
        assert m.side == ("left" if m.name.endswith("_L") else "right")
    assert len(tpl.muscles["MU_L"].fascicles) == 1 and len(tpl.muscles["LVP_L"].fascicles) == 2


def test_embedded_points_valid(tpl: Template, part: SoftPart) -> None:
    for m in tpl.muscles.values():
        for f in m.fascicles:
            for a in f:
                if isinstance(a, EmbeddedPoint):
                    assert a.part == "soft_palate" and a.weights.sum() == pytest.approx(1.0)
                    assert (a.weights >= -1e-9).all()
                    assert np.allclose(a.weights @ part.nodes[a.nodes], a.rest, atol=1e-9)


def test_anchor_roles(tpl: Template, part: SoftPart) -> None:
    for s, sign in (("L", -1), ("R", 1)):
        # notes §2.2: hamulus (109, +-21, 117) mm, pharyngeal anchor (140, +-18, 75) mm (fixed particles)
        for f in tpl.muscles[f"TVP_{s}"].fascicles:
            assert isinstance(f[-1], WorldPoint)
            assert np.allclose(f[-1].position * 1e3, [109, sign * 21, 117], atol=0.5)
        for f in tpl.muscles[f"PP_{s}"].fascicles:
            assert isinstance(f[-1], WorldPoint)
            assert np.allclose(f[-1].position * 1e3, [140, sign * 18, 75], atol=0.5)
        for a in ("PGA", "PGP"):
            first = tpl.muscles[f"{a}_{s}"].fascicles[0][0]
            assert isinstance(first, NodePoint) and first.node in tpl.attachments["soft_palate_tongue"].nodes
            assert part.nodes[first.node, 2] < 0.095  # the inferior end, by the tongue
        pga = palate.anchor_rest_positions(tpl.muscles[f"PGA_{s}"].fascicles[0], part)
        pgp = palate.anchor_rest_positions(tpl.muscles[f"PGP_{s}"].fascicles[0], part)
        assert pga[:, 0].mean() < pgp[:, 0].mean()  # anterior strand has smaller x


def test_left_right_mirror(tpl: Template, part: SoftPart) -> None:
    # landmarks_v4 L/R files are mirror images; anchors may differ by the surface snap (<= SNAP_TOL)
    for name in ("LVP", "MU", "PGA", "PGP", "PP", "TVP"):
        left = np.vstack([palate.anchor_rest_positions(f, part) for f in tpl.muscles[f"{name}_L"].fascicles])
        right = np.vstack([palate.anchor_rest_positions(f, part) for f in tpl.muscles[f"{name}_R"].fascicles])
        assert left.shape == right.shape
        assert np.abs(left * [1, -1, 1] - right).max() < palate.SNAP_TOL + 1e-3


def test_attachments(tpl: Template, part: SoftPart) -> None:
    hard = tpl.attachments["soft_palate_maxilla"]
    assert hard.kind == "rigid" and hard.target == "maxilla" and np.allclose(hard.local, part.nodes[hard.nodes])
    mx = read_surface(fetch("jawTongue/geometry/ubcmaxilla_symmetric.obj"))
    _, d, _ = closest_points_on_mesh(part.nodes[hard.nodes], mx.vertices, mx.faces)
    assert np.median(d) < 2.5e-3  # the hard-palate edge sits on the maxilla (notes: 1.1-2.2 mm for palateV2)
    skull = tpl.attachments["soft_palate_skull_base"]
    assert skull.kind == "fixed" and (part.nodes[skull.nodes, 2] > 0.150).all()
    assert not set(skull.nodes) & set(hard.nodes)
    tongue = tpl.attachments["soft_palate_tongue"]
    assert tongue.kind == "embedded" and tongue.target == "tongue" and tongue.embedding is None
    assert len(tongue.nodes) == 4
    oracle = Path(os.environ["FRANKMJ_ARTISYNTH_DIR"]) / "oracle" / "assembly_sym.json"
    tn = np.array(json.loads(oracle.read_text())["tongue"]["rest_nodes_m"])
    dmin = np.linalg.norm(tn[None] - part.nodes[tongue.nodes][:, None], axis=2).min(1)
    assert (dmin < 6e-3).all()  # the palatoglossus ends lie by the tongue at rest


def test_resolve_tongue_attachment(tpl: Template, part: SoftPart) -> None:
    pts = part.nodes[tpl.attachments["soft_palate_tongue"].nodes]
    lo, hi = pts.min(0) - 0.01, pts.max(0) + 0.01
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    hexes = np.array([[0, 4, 6, 2, 1, 5, 7, 3]])  # x-y-z ordered box as one positive hex
    assert mesh_quality(corners, {"hex": hexes}).n_inverted == 0
    fake = SoftPart("tongue", corners, {"hex": hexes}, Material("linear", 1040.0), Provenance((), "m"))
    t = Template("t", soft={**tpl.soft, "tongue": fake}, attachments=dict(tpl.attachments))
    palate.resolve_tongue_attachment(t)
    emb = t.attachments["soft_palate_tongue"].embedding
    assert emb is not None and len(emb) == len(pts)
    for e, p in zip(emb, pts):
        assert np.allclose(e.weights @ corners[e.nodes], p, atol=1e-9)
    tpl.attachments["soft_palate_tongue"].embedding = None  # keep the module fixture untouched


def test_exciters(tpl: Template) -> None:
    assert set(tpl.exciters) == {"LVP", "MU", "PGA", "PGP", "PP", "TVP"}
    for name, ex in tpl.exciters.items():
        assert ex.targets == [f"{name}_L", f"{name}_R"] and ex.gains == [1.0, 1.0]


def test_bundle_chains() -> None:
    # the palatopharyngeus landmark files declare more markers than they hold (converter.io.amira)
    for side, n in (("L", 17), ("R", 16)):
        pts, chains, _, _ = palate._landmark_set("palatopharyngeus", side)
        assert len(pts) == n and max(max(c) for c in chains) < n
    assert palate.segment_chains(np.array([[1, 2], [2, 3], [5, 6], [6, 0]])) == [[1, 2, 3], [5, 6, 0]]
