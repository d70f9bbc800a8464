"""Face FEM (badinface_oop_csa_midsagittal): mesh, quality, material, muscles, attachments."""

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
from converter.io.attach import read_index_list
from converter.io.surface import read_surface
from converter.template import face
from converter.template.model import EmbeddedPoint, SoftPart, Template

pytestmark = pytest.mark.skipif(not os.environ.get("FRANKMJ_ARTISYNTH_DIR"), reason="needs the local ArtiSynth library")


@pytest.fixture(scope="module")
def tpl() -> Template:
    return face.build_face()


@pytest.fixture(scope="module")
def part(tpl: Template) -> SoftPart:
    return tpl.soft["face"]


def test_mesh_counts_and_frame(part: SoftPart) -> None:
    # notes §3: 8720 nodes, 6024 hex + 318 wedge, bbox x[0.0205,0.1769] y[+-0.0843] z[0.0294,0.2027] m
    assert part.n_nodes == 8720
    assert part.cells["hex"].shape == (6024, 8) and part.cells["wedge"].shape == (318, 6)
    assert np.allclose(part.nodes.min(0), [0.0205, -0.0843, 0.0294], atol=2e-4)
    assert np.allclose(part.nodes.max(0), [0.1769, 0.0843, 0.2027], atol=2e-4)
    assert part.provenance.source_units == "m"


def test_orientation_and_quality_table_3_6(part: SoftPart) -> None:
    q = mesh_quality(part.nodes, part.cells)
    assert q.n_inverted == 0 and q.jr_min > 0
    # thesis Table 3.6: face template eta_mean 53.88 %
    assert q.eta_mean * 100 == pytest.approx(53.88, abs=0.05)
    # the stored hex order is mirrored: every stored hex is inverted, ours are (L K J I P O N M)
    raw = read_ansys_mesh(fetch(face.MESH_NODE), fetch(face.MESH_ELEM))
    assert element_quality(raw.nodes, raw.cells["hex"], "hex").inverted.all()
    assert np.array_equal(part.cells["hex"], raw.cells["hex"][:, [3, 2, 1, 0, 7, 6, 5, 4]])
    assert np.array_equal(part.cells["wedge"], raw.cells["wedge"]) and list(part.cells) == ["hex", "wedge"]
    assert "re-ordered" in part.inverted_handling


def test_material_table_2_2(part: SoftPart) -> None:
    m = part.material
    assert (m.kind, m.c10, m.c20, m.c01, m.density) == ("mooney_rivlin", 2500.0, 1175.0, 0.0, 1040.0)
    assert m.bulk_modulus == pytest.approx(10 * m.c10) and m.incompressible


def test_muscles_table_a2(tpl: Template, part: SoftPart) -> None:
    abbrs = ["DAO", "BUC", "DLI", "MENT", "OOM", "OOP", "LLSAN", "LAO", "RIS", "ZYG", "LLS"]
    assert set(tpl.muscles) == {f"{a}_{s}" for a in abbrs for s in "LR"}
    for m in tpl.muscles.values():
        assert m.law is None and m.fmax == 1.0 and m.structure == "face"
        assert all((s == 1.0).all() for s in m.segment_fmax)
        for f in m.fascicles:
            for a in f:
                assert isinstance(a, EmbeddedPoint) and a.weights.sum() == pytest.approx(1.0)
                assert np.allclose(a.weights @ part.nodes[a.nodes], a.rest, atol=1e-9)
    # thesis Table A.2 rest lengths (cm) = mean fascicle length of the embedded markers
    l0 = {"DAO": 2.69, "DLI": 1.85, "MENT": 1.62, "LLSAN": 3.25, "LAO": 3.49, "RIS": 5.30, "ZYG": 5.57, "LLS": 3.51}
    for abbr, expected in l0.items():
        lengths = [np.linalg.norm(np.diff(face.fascicle_rest_points(f), axis=0), axis=1).sum()
                   for f in tpl.muscles[f"{abbr}_L"].fascicles]
        assert np.mean(lengths) * 100 == pytest.approx(expected, abs=0.06), abbr
    # orbicularis oris marginalis: Table A.2 gives the whole (upper + lower) loop
    oom = sum(np.linalg.norm(np.diff(face.fascicle_rest_points(f), axis=0), axis=1).sum()
              for f in tpl.muscles["OOM_L"].fascicles)
    assert oom * 100 == pytest.approx(7.44, rel=0.03)


def test_left_right_mirror(tpl: Template) -> None:
    # right = mirrored left markers, embedded in the (only approximately symmetric) mesh: equal up to the
    # projection of outside markers onto the surface; stated tolerance 2 mm
    for name, m in tpl.muscles.items():
        if not name.endswith("_L"):
            continue
        r = tpl.muscles[name[:-2] + "_R"]
        assert [len(f) for f in m.fascicles] == [len(f) for f in r.fascicles]
        a = np.vstack([face.fascicle_rest_points(f) for f in m.fascicles])
        b = np.vstack([face.fascicle_rest_points(f) for f in r.fascicles])
        assert np.abs(face.mirror_y(a) - b).max() < 2e-3, name
        assert (a[:, 1] <= face.MIDSAGITTAL_TOL).all() and (b[:, 1] >= -face.MIDSAGITTAL_TOL).all()


def test_jaw_attachment_pose(tpl: Template, part: SoftPart) -> None:
    att = tpl.attachments["face_jaw"]
    assert att.kind == "rigid" and att.target == "jaw" and len(att.nodes) == 329
    assert np.allclose(att.local, part.nodes[att.nodes])
    jaw = read_surface(fetch("jawTongue/geometry/ubcjaw_symmetric.obj"))
    _, d_loaded, _ = closest_points_on_mesh(att.local, jaw.vertices, jaw.faces)
    assert np.median(d_loaded) < 1e-3
    oracle = Path(os.environ["FRANKMJ_ARTISYNTH_DIR"]) / "oracle" / "assembly_sym.json"
    poses = json.loads(oracle.read_text())["bodies"]["jaw"]["other_poses"]
    for name in ("rest", "IP"):
        T = np.array(poses[name])
        moved = face.build_face(jaw_pose=T).attachments["face_jaw"].local
        assert np.allclose(moved @ T[:3, :3].T + T[:3, 3], part.nodes[att.nodes], atol=1e-12)
        _, d, _ = closest_points_on_mesh(moved, jaw.vertices, jaw.faces)
        assert np.median(d) > np.median(d_loaded)  # the face was built against the loaded pose


def test_fixed_attachments(tpl: Template) -> None:
    # notes §3: edge 432, nose 120, zygomatic 6 (2 of them also jaw-attached; the jaw wins)
    a = tpl.attachments
    assert len(a["face_edge"].nodes) == 432 and len(a["face_nose"].nodes) == 120
    listed = set((np.unique(read_index_list(fetch(face.FIXED_LISTS["face_zygomatic"]))) - 1).tolist())
    assert len(listed) == 6
    assert set(a["face_zygomatic"].nodes.tolist()) == listed - set(a["face_jaw"].nodes.tolist())
    sets = [set(a[k].nodes.tolist()) for k in ("face_jaw", "face_edge", "face_nose", "face_zygomatic")]
    assert sum(len(s) for s in sets) == len(set().union(*sets))  # disjoint
    assert all(a[k].kind == "fixed" and a[k].target == "world" for k in ("face_edge", "face_nose", "face_zygomatic"))


def test_exciters(tpl: Template) -> None:
    assert len(tpl.exciters) == 11
    for name, ex in tpl.exciters.items():
        assert ex.targets == [f"{name}_L", f"{name}_R"] and ex.structure == "face"
