"""QL2 CSV readers and the surface reader."""

from __future__ import annotations

import numpy as np
import pytest

from converter.errors import FormatError
from converter.io import read_ql2_attachments, read_ql2_fem, read_ql2_muscles, read_surface, signed_volumes

QL2 = "larynx_QL2/data/larynx_QL2/"


@pytest.mark.parametrize(
    ("name", "n_nodes", "counts"),
    [("larynx_fem.csv", 3034, {"hex": 2064}), ("tongue_fem.csv", 948, {"hex": 740}),
     ("face_fem.csv", 4241, {"wedge": 194, "hex": 2752})],
)
def test_ql2_fems(data, name, n_nodes, counts):
    mesh = read_ql2_fem(data(QL2 + name))
    assert mesh.n_nodes() == n_nodes and mesh.counts() == counts  # NOTES-other §5.2
    np.testing.assert_array_equal(mesh.node_ids, np.arange(n_nodes))  # 0-based
    # ArtiSynth hex order converted: every cell positive in frankmj's convention
    for kind, v in signed_volumes(mesh).items():
        assert (v > 0).all(), kind


def test_ql2_tongue_is_the_hex_tongue(data, oracle):
    mesh = read_ql2_fem(data(QL2 + "tongue_fem.csv"))
    assert round(signed_volumes(mesh)["hex"].sum() * 1e6, 2) == 102.29  # cm³, as tongue.elem
    # same connectivity as tongue.elem (ANSYS order), element by element
    np.testing.assert_array_equal(mesh.cells["hex"], oracle("assembly_sym.json")["tongue"]["hexes_ansys_order"])
    # QL2 frame -> Badin: x_B = z + 0.1322376, y_B = x, z_B = y + 0.0248916 (metres)
    m = np.asarray(oracle("transforms_to_badin.json")["larynx_QL2_to_badin"]["matrix"])
    badin = mesh.nodes @ m[:3, :3].T + m[:3, 3]
    loaded = np.asarray(oracle("assembly_sym.json")["tongue"]["loaded_nodes_m"])  # tongue.node + 2 mm in x
    shift = badin - loaded
    # "≈ the hex tongue": a pure translation of the loaded tongue, (-0.71, 0, +2.76) mm
    assert np.abs(shift - shift.mean(axis=0)).max() < 1e-6
    np.testing.assert_allclose(shift.mean(axis=0) * 1e3, [-0.712, 0.0, 2.762], atol=1e-3)


def test_ql2_muscles(data, oracle):
    tongue = read_ql2_muscles(data(QL2 + "tongue_muscles.csv"))
    assert len(tongue) == 21
    ggp = tongue["genioglossus posterior right"]
    assert len(ggp.elements) == 49 and ggp.fiber_nodes.shape == (128, 2)
    # naming quirk: QL2's "right" tongue bundles are the ANSYS/ArtiSynth "_L" ones (y < 0 in Badin)
    ref = {b["name"]: b for b in oracle("tongue_muscles.json")["bundles"]}
    np.testing.assert_array_equal(ggp.elements, ref["GGP_L"]["elems"])
    np.testing.assert_array_equal(ggp.fiber_nodes, ref["GGP_L"]["fibres"])
    assert tongue["superior longitudinal"].fiber_nodes.shape == (198, 2)
    face = read_ql2_muscles(data(QL2 + "face_muscles.csv"))
    assert len(face) == 20 and not any("superioris " in k and "alaeque" not in k for k in face)  # no LLS
    dao = face["left depressor anguli oris"]
    assert len(dao.elements) == 72 and dao.marker_points.shape == (10, 2, 3)
    np.testing.assert_array_equal(dao.marker_elements[0], [587, 645])
    np.testing.assert_allclose(dao.marker_points[0, 1], dao.marker_points[1, 0])  # chained segments
    larynx = read_ql2_muscles(data(QL2 + "larynx_muscles.csv"))
    assert len(larynx) == 12 and sum(len(m.elements) for m in larynx.values()) == 622


def test_ql2_attachments(data):
    t = read_ql2_attachments(data(QL2 + "tongue_attachments.csv"))
    assert {k: len(v) for k, v in t.items()} == {"hyoid": 56, "mandible": 59}
    f = read_ql2_attachments(data(QL2 + "face_attachments.csv"))
    assert {k: len(v) for k, v in f.items()} == {"mandible": 286, "maxilla": 167}
    lar = read_ql2_attachments(data(QL2 + "larynx_attachments.csv"))
    assert sum(len(v) for v in lar.values()) == 939 and len(lar["thyroid"]) == 471


def test_ql2_errors(tmp_path, check_error):
    p = tmp_path / "x_fem.csv"
    p.write_text("node, 0, 0, 0, 0\nnode, 1, 1, 0, 0\nnode, 2, 0, 1, 0\nnode, 3, 0, 0, 1\nelement, 0, 4, 0, 1, 2, 3,\n")
    with pytest.raises(FormatError) as exc:
        read_ql2_fem(p)
    check_error(exc, p, 5, "4-node elements are not supported")
    p.write_text("node, 0, 0, 0, 0\nelement, 0, 8, 0, 1, 2, 3, 4, 5, 6,\n")
    with pytest.raises(FormatError) as exc:
        read_ql2_fem(p)
    check_error(exc, p, 2, "announces 8 nodes but lists 7")
    p.write_text("node, 0, 0, x, 0\n")
    with pytest.raises(FormatError) as exc:
        read_ql2_fem(p)
    check_error(exc, p, 1, "non-numeric coordinate 'x'")
    p.write_text("element, a muscle, 3\nspring, a muscle, 4\n")
    with pytest.raises(FormatError) as exc:
        read_ql2_muscles(p)
    check_error(exc, p, 2, "unknown record type 'spring'")
    p.write_text("node, 1, hyoid\nnode, x, hyoid\n")
    with pytest.raises(FormatError) as exc:
        read_ql2_attachments(p)
    check_error(exc, p, 2, "'x'")


# ------------------------------------------------------------------------------- surfaces


def test_ubcjaw_symmetric(data):
    m = read_surface(data("jawTongue/geometry/ubcjaw_symmetric.obj"))
    assert m.vertices.shape == (2094, 3) and m.faces.shape == (4184, 3)
    assert round(m.volume() * 1e6, 3) == 62.306  # cm³ (NOTES §2), metres as stored
    # watertight: every edge shared by exactly two faces
    e = np.sort(np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]], m.faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert (counts == 2).all()


def test_textured_obj_keeps_vertex_order(data):
    path = data("jawTongue/geometry/badinairwaylips_morphed_n.obj")
    m = read_surface(path)
    assert m.vertices.shape == (8064, 3) and m.faces.shape == (15315, 3)  # NOTES-other §6
    first = next(line for line in path.read_text().splitlines() if line.startswith("v "))
    np.testing.assert_allclose(m.vertices[0], [float(t) for t in first.split()[1:4]])


def test_obj_quads_negative_indices_and_stl(tmp_path):
    p = tmp_path / "q.obj"
    p.write_text("# quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 4/1\nf -4//1 -2//1 -1//1\n")
    m = read_surface(p)
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]]
    import trimesh

    box = trimesh.creation.box()
    stl = tmp_path / "b.stl"
    box.export(stl)
    s = read_surface(stl)
    assert s.faces.shape == (12, 3) and s.volume() == pytest.approx(1.0)


def test_surface_errors(tmp_path, check_error):
    p = tmp_path / "a.obj"
    p.write_text("v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(FormatError) as exc:
        read_surface(p)
    check_error(exc, p, 2, "NaN vertex coordinate")
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
    with pytest.raises(FormatError) as exc:
        read_surface(p)
    check_error(exc, p, 4, "references vertex 4")
    p.write_text("v 0 0 0\n")
    with pytest.raises(FormatError) as exc:
        read_surface(p)
    check_error(exc, p, None, "no faces")
    p.write_text("# nothing\n")
    with pytest.raises(FormatError) as exc:
        read_surface(p)
    check_error(exc, p, None, "no vertices")
    q = tmp_path / "a.off"
    q.write_text("OFF\n")
    with pytest.raises(FormatError) as exc:
        read_surface(q)
    check_error(exc, q, None, "unsupported surface format '.off'")


def test_ply_surface_encloses_the_tetgen_volume(data):
    """The TetGen input surface (PLY, mm) encloses exactly the volume of the tets TetGen made."""
    from converter.io import read_tetgen

    ply = read_surface(data("palateV2/geometry/softPalate_v9.3_tetgen.ply"))
    assert ply.vertices.shape == (892, 3) and ply.faces.shape == (1780, 3)
    tets = read_tetgen(data("palateV2/geometry/softPalate_v9.3_tetgen.node"),
                       data("palateV2/geometry/softPalate_v9.3_tetgen.ele"))
    np.testing.assert_allclose(tets.nodes[:892], ply.vertices, atol=1e-5)  # TetGen keeps input points first
    assert ply.volume() == pytest.approx(signed_volumes(tets)["tet"].sum(), rel=1e-6)
