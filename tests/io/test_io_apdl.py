"""APDL macros: tongue CreateMuscles.mac / Fibers.mac (vs NOTES §7.4 and the oracle), face muscles."""

from __future__ import annotations

import numpy as np
import pytest

from converter.errors import FormatError
from converter.io import ids_to_indices, parse_assignments, read_ansys_nodes, read_face_muscles, read_fibers
from converter.io import read_muscle_elements

STYLOID = {4037: 947, 4042: 946}

# NOTES-jaw-hyoid-tongue §7.4: bundle -> (elements, fascicles, fibre segments)
TABLE = {
    "GGP": (49, 12, 128), "GGM": (11, 4, 36), "GGA": (14, 6, 44), "STY": (16, 9, 65), "GH": (12, 6, 36),
    "MH": (24, 14, 56), "HG": (20, 10, 50), "VERT": (94, 27, 90), "TRANS": (132, 51, 127), "IL": (14, 4, 56),
}
ORDER = ["GGP_L", "GGP_R", "GGM_L", "GGM_R", "GGA_L", "GGA_R", "STY_L", "STY_R", "GH_L", "GH_R", "MH_L", "MH_R",
         "HG_L", "HG_R", "VERT_L", "VERT_R", "TRANS_L", "TRANS_R", "IL_L", "IL_R", "SL"]


@pytest.fixture(scope="module")
def tongue_muscles(data):
    elems = read_muscle_elements(data("tongue3d/geometry/CreateMuscles.mac"), max_id=740)
    fibres = read_fibers(data("tongue3d/geometry/Fibers.mac"), list(elems), id_map=STYLOID)
    return elems, fibres


def test_bundles_against_notes(tongue_muscles):
    elems, fibres = tongue_muscles
    assert list(elems) == ORDER and list(fibres) == ORDER
    for name in ORDER:
        n_el, n_fasc, n_seg = TABLE.get(name.split("_")[0], (102, 22, 198))  # SL is the last row
        assert len(elems[name]) == n_el, name
        assert len(fibres[name]) == n_fasc, name
        assert sum(len(c) - 1 for c in fibres[name]) == n_seg, name
    assert 125 in elems["GGP_L"] and 125 in elems["GGM_L"]  # element ID 126 in both (NOTES §7.2)
    assert all(e.min() >= 0 and e.max() < 740 for e in elems.values())
    # styloid points: STY_L fibres end at node 947 (left), STY_R at 946 (NOTES §7.3)
    assert {int(c[-1]) for c in fibres["STY_L"]} == {947}
    assert {int(c[-1]) for c in fibres["STY_R"]} == {946}
    assert max(int(c.max()) for f in fibres.values() for c in f) == 947


def test_bundles_against_oracle(tongue_muscles, oracle):
    elems, fibres = tongue_muscles
    ref = oracle("tongue_muscles.json")["bundles"]
    assert [b["name"] for b in ref] == ORDER
    for b in ref:
        np.testing.assert_array_equal(elems[b["name"]], b["elems"])
        assert [c.tolist() for c in fibres[b["name"]]] == b["fascicles"]
        segs = [[int(c[i]), int(c[i + 1])] for c in fibres[b["name"]] for i in range(len(c) - 1)]
        assert segs == b["fibres"]


def test_default_id_map_is_id_minus_one(data):
    fibres = read_fibers(data("tongue3d/geometry/Fibers.mac"), ORDER)
    assert int(fibres["STY_L"][0][-1]) == 4036 and int(fibres["GGP_L"][0][0]) == 397  # FIBER(1,1,1)=398


def test_face_muscles(data):
    muscles = read_face_muscles(data("face/geometry/face_muscles_topology_flynn.mac"))
    assert list(muscles) == ["DAO", "BUC", "DLI", "MENT", "MAS", "OOM", "OOP", "LLSAN", "LAO", "RIS", "ZYG", "LLS"]
    points = {k: [len(f) for f in v] for k, v in muscles.items()}
    # NOTES-other §3 table: points per fibre (left side); MAS is deleted after loading
    assert points == {"DAO": [7, 5], "BUC": [6, 6], "DLI": [6, 5], "MENT": [5, 6], "MAS": [6, 6, 6, 6],
                      "OOM": [8, 7], "OOP": [9, 7], "LLSAN": [9, 7], "LAO": [6], "RIS": [6], "ZYG": [8], "LLS": [8]}
    np.testing.assert_array_equal(muscles["DAO"][0][:3], [114011, 114012, 114013])
    ids, xyz = read_ansys_nodes(data("face/geometry/face_muscles_CH_with_LLS.node"))
    for name, fib in muscles.items():
        rows = [ids_to_indices(f, ids) for f in fib]
        if name == "MAS":
            assert all((r < 0).all() for r in rows)  # its markers are absent from the node file
        else:
            assert all((r >= 0).all() for r in rows), name
            assert all((xyz[r, 1] <= 1e-4).all() for r in rows), name  # left side (y <= 0)


def _w(tmp_path, text, name="m.mac"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", "\r\n").encode("latin-1"))
    return p


def test_esel_ranges_increments_and_unselect(tmp_path):
    p = _w(tmp_path, "! D\xe9finition\nnb_muscles = 2\nmuscleName(1) = 'A'\nmuscleName(2)= 'B'\n"
           "ESEL,S,ELEM,,10,14,2\nESEL,A,ELEM,,3\nCM,A,ELEM\nESEL,S,ELEM,,1,5\nESEL,U,ELEM,,2,3\n"
           "ESEL,A,ELEM,,10\t! comment\nCM,B,ELEM \nCMGRP,AB,A,B\nESEL,NONE\nCM,EMPTY,ELEM\n*DIM,X,,3")
    out = read_muscle_elements(p)
    assert list(out) == ["A", "B"]
    np.testing.assert_array_equal(out["A"], [9, 11, 13, 2])
    np.testing.assert_array_equal(out["B"], [0, 3, 4, 9])


def test_apdl_errors(tmp_path, check_error):
    p = _w(tmp_path, "muscleName(1) = 'A'\nESEL,A,ELEM,,3\nCM,A,ELEM\n")
    with pytest.raises(FormatError) as exc:
        read_muscle_elements(p)
    check_error(exc, p, 2, "ESEL,A before any ESEL,S")
    p = _w(tmp_path, "muscleName(1) = 'A'\nmuscleName(2) = 'B'\nESEL,S,ELEM,,3\nCM,A,ELEM\n")
    with pytest.raises(FormatError) as exc:
        read_muscle_elements(p)
    check_error(exc, p, 2, "'B'", "no 'CM,B,ELEM' block")
    p = _w(tmp_path, "ESEL,S,ELEM,,3,x\nCM,A,ELEM\n")
    with pytest.raises(FormatError) as exc:
        read_muscle_elements(p)
    check_error(exc, p, 1, "ESEL range")
    p = _w(tmp_path, "ESEL,S,ELEM,,741\nCM,A,ELEM\n")
    with pytest.raises(FormatError) as exc:
        read_muscle_elements(p, max_id=740)
    check_error(exc, p, 1, "741")
    # fibres: a declared node that is missing, a bad subscript, a muscle index out of range
    fib = "NB_FIBERS(1)=1\nNB_NODES_FIBER(1,1)=3\nFIBER(1,1,1)=5\nFIBER(2,1,1)=6\n"
    p = _w(tmp_path, fib)
    with pytest.raises(FormatError) as exc:
        read_fibers(p, ["A"])
    check_error(exc, p, 2, "should have 3 nodes but node 3 is not defined")
    p = _w(tmp_path, fib + "FIBER(3,1,1)=abc\n")
    with pytest.raises(FormatError) as exc:
        read_fibers(p, ["A"])
    check_error(exc, p, 5, "expected an integer")
    p = _w(tmp_path, fib.replace("FIBER(2,1,1)", "FIBER(2,i,1)"))
    with pytest.raises(FormatError) as exc:
        parse_assignments(p)
    check_error(exc, p, 4, "subscripts must be positive integers")
    p = _w(tmp_path, fib + "FIBER(3,1,1)=7\nNB_FIBERS(2)=0\n")
    assert [c.tolist() for c in read_fibers(p, ["A", "B"])["A"]] == [[4, 5, 6]]
    with pytest.raises(FormatError) as exc:
        read_fibers(p, ["A"])
    check_error(exc, p, 6, "NB_FIBERS(2)", "outside 1..1")


def test_face_macro_layout_is_muscle_first(tmp_path, check_error):
    p = _w(tmp_path, "nb_muscles = 2\nACTIV(1) = AAA\t! first\nNB_FIBERS(1)=1\nNB_NODES_FIBER(1,1)= 2\n"
           "FIBER(1,1,1)= 100\nFIBER(1,1,2)= 200\n!FIBER(1,1,3)= 300\n")
    out = read_face_muscles(p)
    assert list(out) == ["AAA", "muscle2"]
    assert [f.tolist() for f in out["AAA"]] == [[100, 200]] and out["muscle2"] == []
    p = _w(tmp_path, "NB_FIBERS(1)=1\nNB_NODES_FIBER(1,1)= 1\nFIBER(1,1,1)= 100\n")
    with pytest.raises(FormatError) as exc:
        read_face_muscles(p)
    check_error(exc, p, 2, "at least 2")
