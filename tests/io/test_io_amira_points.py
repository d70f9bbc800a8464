"""Amira landmark sets, plain point lists and 4x4 transforms."""

from __future__ import annotations

import numpy as np
import pytest

from converter.errors import FormatError
from converter.io import read_landmarks, read_points, read_transform

AMIRA_HEAD = "# AmiraMesh 3D ASCII 2.0\n\n\ndefine Markers {n}\n\nParameters {{\n    NumSets {k},\n" \
             '    ContentType "LandmarkSet"\n}}\n\n'


def test_dynjaw_landmarks_cm(data):
    sets = read_landmarks(data("dynjaw/geometry/lat.landmarkAscii"))
    assert len(sets) == 1 and sets[0].shape == (2, 3)
    np.testing.assert_allclose(sets[0], [[5.83109, -0.883802, 14.4003], [3.75918, 0.787506, 5.76585]])
    (mem,) = read_landmarks(data("dynjaw/geometry/lthMem.landmarkAscii"))
    assert mem.shape == (8, 3)


def test_palate_landmarks_count_quirk(data, check_error):
    path = data("palate/landmarks_v4/LM_palatopharyngeus_L.landmarkAscii")
    with pytest.raises(FormatError) as exc:
        read_landmarks(path)
    check_error(exc, path, 14, "17 points but 'define Markers' says 23")
    (pts,) = read_landmarks(path, check_count=False)
    assert pts.shape == (17, 3)
    np.testing.assert_allclose(pts[-1], [140, -18, 75])  # mm, the pharyngeal-wall point
    # a file whose last line has no newline
    (tvp,) = read_landmarks(data("palate/landmarks_v4/LM_tensor-veli-palitini_L.landmarkAscii"))
    assert tvp.shape == (11, 3)
    np.testing.assert_allclose(tvp[[0, -1]], [[109, -21, 117], [109, -18.5, 117]])


def test_multi_set_file(tmp_path):
    text = AMIRA_HEAD.format(n=2, k=3) + "Markers { float[3] Coordinates } @1\nMarkers2 { float[3] Coordinates } @2\n" \
        "Markers3 { float[3] Coordinates } @3\n\n# Data section follows\n@1\n1 2 3\n4 5 6\n\n@2\n0 0 0\n7 8 9\n" \
        "@3\n1e1 -2.5e0 3\n4 5 6\n"
    p = tmp_path / "m.landmarkAscii"
    p.write_bytes(text.replace("\n", "\r\n").encode())
    sets = read_landmarks(p)
    assert [s.shape for s in sets] == [(2, 3)] * 3
    np.testing.assert_allclose(sets[1], [[0, 0, 0], [7, 8, 9]])  # (0,0,0) kept
    np.testing.assert_allclose(sets[2][0], [10, -2.5, 3])
    # fibre j across sets
    fibre0 = np.stack([s[0] for s in sets])
    np.testing.assert_allclose(fibre0, [[1, 2, 3], [0, 0, 0], [10, -2.5, 3]])


def test_landmark_errors(tmp_path, check_error):
    body = "Markers { float[3] Coordinates } @1\n\n# Data section follows\n@1\n"
    p = tmp_path / "a.landmarkAscii"
    p.write_text(AMIRA_HEAD.format(n=2, k=1) + body + "1 2 3\n4 five 6\n")
    with pytest.raises(FormatError) as exc:
        read_landmarks(p)
    check_error(exc, p, 16, "non-numeric coordinate 'five'")
    p.write_text(AMIRA_HEAD.format(n=2, k=1) + body + "1 2 3\n4 5\n")
    with pytest.raises(FormatError) as exc:
        read_landmarks(p)
    check_error(exc, p, 16, "got 2 numbers")
    p.write_text(AMIRA_HEAD.format(n=1, k=2) + body + "1 2 3\n")
    with pytest.raises(FormatError) as exc:
        read_landmarks(p)
    check_error(exc, p, None, "NumSets is 2")
    p.write_text("98.5 -2 124.5\n")  # palate/landmarks_v4/temp has such a header-less file
    with pytest.raises(FormatError) as exc:
        read_landmarks(p)
    check_error(exc, p, 1, "not an AmiraMesh file")


def test_ubcmarkers_and_posture(data):
    m = read_points(data("jawTongue/geometry/ubcmarkers.txt"), expected_rows=96)
    assert m.shape == (96, 3)
    np.testing.assert_allclose(m[0], [0.09671912524058475, -0.05383029269622901, 0.20106347432192018])
    assert np.abs(m).max() < 0.3  # metres
    rest = read_points(data("jawTongue/geometry/tongue_rest_il01.txt"), expected_rows=948)
    # mm; the last row is styloid node 947 = (0.15184, -0.03589, 0.125) m after the +2 mm shift
    np.testing.assert_allclose(rest[947], [151.84029, -35.891287, 125.0], atol=1e-9)
    np.testing.assert_allclose(rest[946], [151.84029, 35.891287, 125.0], atol=1e-9)


def test_posture_matches_oracle(data, oracle):
    rest = read_points(data("jawTongue/geometry/tongue_rest_il01.txt"), expected_rows=948)
    np.testing.assert_allclose(rest * 1e-3, oracle("assembly_sym.json")["tongue"]["rest_nodes_m"], atol=1e-12)


def test_points_errors(tmp_path, check_error):
    p = tmp_path / "p.txt"
    p.write_text("1 2 3\n4 5 6 7\n")
    with pytest.raises(FormatError) as exc:
        read_points(p)
    check_error(exc, p, 2, "expected 3 numbers", "got 4")
    p.write_text("1 2 3\n4 5 6\n")
    with pytest.raises(FormatError) as exc:
        read_points(p, expected_rows=948)
    check_error(exc, p, 2, "expected 948 points, file has 2")
    p.write_text("1 2 3\ninf 5 6\n")
    with pytest.raises(FormatError) as exc:
        read_points(p)
    check_error(exc, p, 2, "infinite coordinate")


def test_xbadin_transform(data, oracle):
    t = read_transform(data("jawTongue/geometry/XBadinJawToSymmetric.txt"))
    np.testing.assert_allclose(t, oracle("transforms_to_badin.json")["XBadinJawToSymmetric"]["matrix"], atol=0)
    np.testing.assert_allclose(t[:3, 3], [0.064, -4.994, 0.046], atol=1e-3)  # mm (NOTES §4.1)
    angle_z = np.degrees(np.arctan2(t[1, 0], t[0, 0]))
    assert angle_z == pytest.approx(1.6, abs=0.05)


def test_transform_errors(tmp_path, check_error):
    p = tmp_path / "t.txt"
    p.write_text("[ 1 0 0 1\n 0 1 0 2\n 0 0 1 3\n 0 0 0 1 ]\n")
    np.testing.assert_allclose(read_transform(p)[:3, 3], [1, 2, 3])
    p.write_text("1 0 0 1\n0 1 0 2\n0 0 1 3\n")
    with pytest.raises(FormatError) as exc:
        read_transform(p)
    check_error(exc, p, 1, "expected 16 numbers", "got 12")
    p.write_text("1 0 0 1\n0 1 0 2\n0 0 1 3\n0 0 1 1\n")
    with pytest.raises(FormatError) as exc:
        read_transform(p)
    check_error(exc, p, None, "last row must be 0 0 0 1")
    p.write_text("2 0 0 1\n0 1 0 2\n0 0 1 3\n0 0 0 1\n")
    with pytest.raises(FormatError) as exc:
        read_transform(p)
    check_error(exc, p, None, "not a rotation")
    p.write_text("-1 0 0 1\n0 1 0 2\n0 0 1 3\n0 0 0 1\n")
    with pytest.raises(FormatError) as exc:
        read_transform(p)
    check_error(exc, p, None, "reflection")
