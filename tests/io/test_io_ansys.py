"""ANSYS .node/.elem readers: the real tongue, face and palate meshes, and malformed synthetic files."""

from __future__ import annotations

import numpy as np
import pytest

from converter.errors import FormatError
from converter.io import read_ansys_elements, read_ansys_mesh, read_ansys_nodes, signed_volumes
from converter.io.ansys import _ROTATIONS, classify_element

TONGUE = ("tongue3d/geometry/tongue.node", "tongue3d/geometry/tongue.elem")
FACE = ("face/geometry/badinface_oop_csa_midsagittal.node", "face/geometry/badinface_oop_csa_midsagittal.elem")
PALATE = ("palate/geometry/softPalate_adjustV1.node", "palate/geometry/softPalate_adjustV1.elem")

UNIT_CUBE = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], float)


# ------------------------------------------------------------------------------- real files


def test_tongue(data, oracle):
    mesh = read_ansys_mesh(*(data(p) for p in TONGUE))
    assert mesh.counts() == {"hex": 740} and mesh.n_cells() == 740
    assert mesh.nodes.shape == (946, 3)
    np.testing.assert_array_equal(mesh.node_ids, np.arange(1, 947))  # NOTES §6.1: ids 1..946 in order
    np.testing.assert_array_equal(mesh.cell_ids["hex"], np.arange(1, 741))
    # metres, as stored (the tongue is ~7 cm long)
    assert 0.06 < np.ptp(mesh.nodes[:, 0]) < 0.08
    vol = signed_volumes(mesh)["hex"]
    assert (vol > 0).all()  # all positive in ANSYS order (NOTES §6.1)
    assert round(vol.sum() * 1e6, 2) == 102.29  # cm³ (NOTES §12)
    ref = oracle("assembly_sym.json")["tongue"]["hexes_ansys_order"]
    np.testing.assert_array_equal(mesh.cells["hex"], ref)
    assert mesh.source == tuple(str(data(p)) for p in TONGUE)


def test_tongue_elements_raw(data):
    el = read_ansys_elements(data(TONGUE[1]))
    assert len(el) == 740 and el.nodes.shape == (740, 8) and el.attributes.shape == (740, 5)
    assert (el.attributes == [1, 1, 1, 1, 0]).all()
    np.testing.assert_array_equal(el.nodes[0], [11, 9, 8, 10, 170, 171, 168, 169])
    assert el.lines[0] == 1 and el.lines[-1] == 740 and not el.extra_nodes


def test_face_hex_and_wedges(data):
    node_path, elem_path = (data(p) for p in FACE)
    mesh = read_ansys_mesh(node_path, elem_path)
    assert mesh.n_nodes() == 8720
    assert mesh.counts() == {"wedge": 318, "hex": 6024}
    assert mesh.n_cells() == 6342
    # metres, bbox from NOTES-other §3
    np.testing.assert_allclose(mesh.nodes.min(axis=0)[[0, 2]], [0.0205, 0.0294], atol=1e-4)
    np.testing.assert_allclose(mesh.nodes.max(axis=0), [0.1769, 0.0843, 0.2027], atol=1e-4)
    # every wedge is the distinct node set of its degenerate hex (I J K K M N O O -> I J K M N O)
    el = read_ansys_elements(elem_path)
    row = {int(e): i for i, e in enumerate(el.ids)}
    for cells, eid in zip(mesh.cells["wedge"], mesh.cell_ids["wedge"]):
        raw = el.nodes[row[int(eid)]]
        assert raw[2] == raw[3] and raw[6] == raw[7]
        np.testing.assert_array_equal(mesh.node_ids[cells], raw[[0, 1, 2, 4, 5, 6]])
    # orientation is kept from the file: the face's hexes are all stored clockwise (negative in
    # ANSYS order) while its wedges are positive; the readers do not flip anything.
    vol = signed_volumes(mesh)
    assert (vol["hex"] < 0).all() and (vol["wedge"] > 0).all()
    assert round(float(np.abs(vol["hex"]).sum() + vol["wedge"].sum()) * 1e6, 1) == 677.9  # cm³


def test_palate_zero_padded_tets(data):
    mesh = read_ansys_mesh(*(data(p) for p in PALATE))
    assert mesh.counts() == {"tet": 4119} and mesh.n_nodes() == 1309  # NOTES-other §2.2
    vol = signed_volumes(mesh)["tet"]
    assert (vol < 0).sum() == 17  # the file mixes orientations; kept as stored
    assert 80 < mesh.nodes[:, 0].min() < 100  # mm


def test_face_muscle_markers(data):
    ids, xyz = read_ansys_nodes(data("face/geometry/face_muscles_CH_with_LLS.node"))
    assert len(ids) == 240 and ids.min() == 114011 and ids.max() == 134228
    assert xyz.shape == (240, 3)
    np.testing.assert_allclose(xyz[0], [0.076282521, -0.020085888, 0.065392682])


# ------------------------------------------------------------------------------- synthetic files


def _write(tmp_path, name: str, text: str, newline: str = "\n"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


def _cube_nodes(tmp_path, ids=range(1, 9), fmt="{:8d}{:20.12E}{:20.12E}{:20.12E}"):
    lines = [fmt.format(i, *x) for i, x in zip(ids, UNIT_CUBE - 0.5)]
    return _write(tmp_path, "cube.node", "\n".join(lines) + "\n")


def _elem_line(nodes, eid, attrs=(1, 1, 1, 1, 0)) -> str:
    return "".join(f"{v:6d}" for v in (*nodes, *attrs)) + f"{eid:6d}"


def test_fortran_numbers_run_together_and_crlf(tmp_path):
    # fixed-width floats with no blank before a negative number, CRLF line ends
    p = _write(tmp_path, "a.node", "       1 0.57E-01-0.40E-02 0.1D+01\n       2-0.5E+00-1.0-2.5E-01\n", "\r\n")
    ids, xyz = read_ansys_nodes(p)
    np.testing.assert_array_equal(ids, [1, 2])
    np.testing.assert_allclose(xyz, [[0.057, -0.004, 1.0], [-0.5, -1.0, -0.25]])


def test_ids_need_not_be_one_to_n(tmp_path):
    node = _cube_nodes(tmp_path, ids=range(101, 109))
    elem = _write(tmp_path, "cube.elem", _elem_line(range(101, 109), 7) + "\n")
    mesh = read_ansys_mesh(node, elem)
    np.testing.assert_array_equal(mesh.cells["hex"], [list(range(8))])
    np.testing.assert_array_equal(mesh.cell_ids["hex"], [7])
    assert signed_volumes(mesh)["hex"][0] == pytest.approx(1.0)


def test_fixed_width_element_columns(tmp_path):
    """6-wide columns (widths from the first line); 6-digit ids on later lines run together."""
    big = [100001, 100002, 100003, 100004, 100005, 100006, 100007, 100008]
    lines = [f"{i:8d} {x:.1f} {y:.1f} {z:.1f}" for i, (x, y, z) in zip([*range(1, 9), *big], [*UNIT_CUBE, *UNIT_CUBE])]
    node = _write(tmp_path, "w.node", "\n".join(lines) + "\n")
    first = _elem_line(range(1, 9), 1)
    second = "".join(f"{v:6d}" for v in big) + "     1     1     1     1     0     2"
    assert len(second.split()) < 14  # would defeat a whitespace split
    elem = _write(tmp_path, "w.elem", f"{first}\n{second}\n")
    el = read_ansys_elements(elem)
    np.testing.assert_array_equal(el.nodes, [list(range(1, 9)), big])
    np.testing.assert_array_equal(el.ids, [1, 2])
    mesh = read_ansys_mesh(node, elem)
    np.testing.assert_array_equal(mesh.cells["hex"], [list(range(8)), list(range(8, 16))])


@pytest.mark.parametrize("rot", [0, 5, 13, 23])
def test_degenerate_patterns_keep_orientation(tmp_path, rot):
    """Wedge, pyramid and tet written as degenerate hexes in any of the 24 proper relabellings."""
    perm = _ROTATIONS[rot]
    # canonical ANSYS forms on the unit cube (ids = corner + 1): wedge K=L O=P, pyramid M=N=O=P,
    # tet K=L M=N=O=P; positive volume in frankmj's convention
    cases = {
        "wedge": ([1, 2, 3, 3, 5, 6, 7, 7], 0.5),
        "pyramid": ([1, 2, 3, 4, 5, 5, 5, 5], 1 / 3),
        "tet": ([1, 2, 3, 3, 5, 5, 5, 5], 1 / 6),
    }
    node = _cube_nodes(tmp_path)
    for kind, (canonical, vol) in cases.items():
        row = [0] * 8
        for i, p in enumerate(perm):  # the same solid, its corners listed in another order
            row[p] = canonical[i]
        elem = _write(tmp_path, f"{kind}.elem", _elem_line(row, 1) + "\n")
        mesh = read_ansys_mesh(node, elem)
        assert mesh.counts() == {kind: 1}
        assert signed_volumes(mesh)[kind][0] == pytest.approx(vol)
        # the mirrored listing (bottom and top swapped) comes out inverted, not silently flipped
        mirrored = row[4:] + row[:4]
        elem = _write(tmp_path, f"{kind}_m.elem", _elem_line(mirrored, 1) + "\n")
        assert signed_volumes(read_ansys_mesh(node, elem))[kind][0] == pytest.approx(-vol)


def test_classify_element_patterns():
    assert classify_element([1, 2, 3, 3, 5, 6, 7, 7]) == ("wedge", (1, 2, 3, 5, 6, 7))
    assert classify_element([1, 2, 3, 4, 5, 5, 5, 5]) == ("pyramid", (1, 2, 3, 4, 5))
    assert classify_element([1, 2, 3, 3, 4, 4, 4, 4]) == ("tet", (1, 2, 3, 4))
    assert classify_element([7, 8, 9, 10, 0, 0, 0, 0]) == ("tet", (7, 8, 9, 10))
    assert classify_element([1, 2, 3, 4, 5, 6, 7, 7]) is None  # 7 distinct nodes
    assert classify_element([1, 1, 2, 3, 4, 4, 5, 6]) is not None  # wedge collapsed on edge I-J
    assert classify_element([1, 0, 2, 3, 4, 0, 0, 0]) is None  # zeros not trailing


def test_error_wrong_column_count(tmp_path, check_error):
    node = _cube_nodes(tmp_path)
    nine = "".join(f"{v:6d}" for v in (1, 2, 3, 4, 5, 6, 7, 8, 1))
    elem = _write(tmp_path, "bad.elem", _elem_line(range(1, 9), 1) + "\n" + nine + "\n")
    with pytest.raises(FormatError) as exc:
        read_ansys_elements(elem)
    check_error(exc, elem, 2, "expected 14 integer columns, got 9")
    with pytest.raises(FormatError):
        read_ansys_mesh(node, elem)


def test_error_non_integer_element_value(tmp_path, check_error):
    elem = _write(tmp_path, "bad.elem", _elem_line(range(1, 9), 1).replace("     5", "   5.0", 1) + "\n")
    with pytest.raises(FormatError) as exc:
        read_ansys_elements(elem)
    check_error(exc, elem, 1, "'5.0'")


def test_error_non_numeric_and_nan_coordinates(tmp_path, check_error):
    p = _write(tmp_path, "a.node", "1 0.0 0.0 0.0\n2 0.1 abc 0.3\n")
    with pytest.raises(FormatError) as exc:
        read_ansys_nodes(p)
    check_error(exc, p, 2, "non-numeric coordinate 'abc'")
    p = _write(tmp_path, "b.node", "1 0.0 0.0 0.0\n\n3 NaN 0.0 0.0\n")
    with pytest.raises(FormatError) as exc:
        read_ansys_nodes(p)
    check_error(exc, p, 3, "NaN coordinate")
    p = _write(tmp_path, "c.node", "1 0.0 0.0\n")
    with pytest.raises(FormatError) as exc:
        read_ansys_nodes(p)
    check_error(exc, p, 1, "got 3")
    p = _write(tmp_path, "d.node", "1 0 0 0\n2 1 1 1\n1 2 2 2\n")
    with pytest.raises(FormatError) as exc:
        read_ansys_nodes(p)
    check_error(exc, p, 3, "duplicate node id 1")


def test_error_unknown_node_and_bad_pattern(tmp_path, check_error):
    node = _cube_nodes(tmp_path)
    text = _elem_line(range(1, 9), 1) + "\n" + _elem_line([1, 2, 3, 4, 5, 6, 7, 99], 2) + "\n"
    elem = _write(tmp_path, "u.elem", text)
    with pytest.raises(FormatError) as exc:
        read_ansys_mesh(node, elem)
    check_error(exc, elem, 2, "unknown node id 99", "element 2")
    elem = _write(tmp_path, "p.elem", _elem_line([1, 2, 3, 4, 5, 6, 7, 7], 5) + "\n")
    with pytest.raises(FormatError) as exc:
        read_ansys_mesh(node, elem)
    check_error(exc, elem, 1, "unsupported node pattern", "element 5")


def test_quadratic_continuation_line(tmp_path, check_error):
    node = _cube_nodes(tmp_path)
    elem = _write(tmp_path, "q.elem", _elem_line([1, 2, 3, 4, 5, 6, 7, 8], 1) + "\n     1     2\n")
    el = read_ansys_elements(elem)
    assert list(el.extra_nodes) == [0]
    np.testing.assert_array_equal(el.extra_nodes[0], [1, 2])
    with pytest.raises(FormatError) as exc:
        read_ansys_mesh(node, elem)
    check_error(exc, elem, 1, "10-node quadratic")


def test_error_empty_files(tmp_path, check_error):
    p = _write(tmp_path, "e.node", "\n\n")
    with pytest.raises(FormatError) as exc:
        read_ansys_nodes(p)
    check_error(exc, p, None, "no nodes")
    p = _write(tmp_path, "e.elem", "")
    with pytest.raises(FormatError) as exc:
        read_ansys_elements(p)
    check_error(exc, p, None, "no elements")
