"""Index lists (real attachment files) and ModelTemplate .attach blocks (synthetic: none in the registry)."""

from __future__ import annotations

import numpy as np
import pytest

from converter.errors import FormatError
from converter.io import read_attach, read_index_list


def test_tongue_attachment_lists(data, oracle):
    jaw = read_index_list(data("jawTongue/geometry/jawAttachmentsStephanie.txt"))
    hyoid = read_index_list(data("jawTongue/geometry/hyoidAttachmentsPartial.txt"))
    assert len(jaw) == 59 and len(hyoid) == 56  # NOTES §8
    assert jaw[:3].tolist() == [362, 363, 364] and hyoid[:3].tolist() == [6, 14, 21]
    ref = oracle("assembly_sym.json")["tongue"]
    np.testing.assert_array_equal(jaw, ref["jaw_attached"])  # 0-based, as stored
    np.testing.assert_array_equal(hyoid, ref["hyoid_attached"])
    assert len(np.unique(jaw)) == 59 and jaw.max() < 946


def test_face_lists(data):
    jaw = read_index_list(data("face/geometry/face_jaw_attachments.txt"))
    assert len(jaw) == 329 and jaw[:3].tolist() == [37, 43, 44]
    edge = read_index_list(data("face/geometry/edge_nodes.nodenum"))  # one id per line
    assert len(edge) == 432 and edge[0] == 3292
    nose = read_index_list(data("face/geometry/nose_nodes_to_fix.txt"))  # tab-separated
    assert len(nose) == 120
    assert len(read_index_list(data("face/geometry/face_hyoid_attachments.txt"))) == 18


def test_attach_blocks(tmp_path):
    p = tmp_path / "Tongue.attach"
    p.write_text("# Tongue nodes attached to bodies\nMandible 3\n0 5\n  7 end\n\nfix 2 11 12 # pinned\n"
                 "Hyoid 0\nend\n")
    blocks = read_attach(p)
    assert [b.body for b in blocks] == ["Mandible", "fix", "Hyoid"]
    assert blocks[0].indices.tolist() == [0, 5, 7] and blocks[1].indices.tolist() == [11, 12]
    assert blocks[2].indices.size == 0


def test_attach_errors(tmp_path, check_error):
    p = tmp_path / "a.attach"
    p.write_text("Mandible 3 1 2\n")
    with pytest.raises(FormatError) as exc:
        read_attach(p)
    check_error(exc, p, 1, "announces 3 indices but only 2 follow")
    p.write_text("Mandible 2 1 2 3\n")
    with pytest.raises(FormatError) as exc:
        read_attach(p)
    check_error(exc, p, 1, "expected a body name, got the number '3'")
    p.write_text("Mandible two 1 2\n")
    with pytest.raises(FormatError) as exc:
        read_attach(p)
    check_error(exc, p, 1, "expected a node count")
    p.write_text("Mandible 2\n1\n-4\n")
    with pytest.raises(FormatError) as exc:
        read_attach(p)
    check_error(exc, p, 3, "negative node index '-4'")
    p.write_text("# only a comment\n")
    with pytest.raises(FormatError) as exc:
        read_attach(p)
    check_error(exc, p, None, "no attachment blocks")


def test_index_list_errors(tmp_path, check_error):
    p = tmp_path / "l.txt"
    p.write_text("1 2 3\n4 5.5 6\n")
    with pytest.raises(FormatError) as exc:
        read_index_list(p)
    check_error(exc, p, 2, "non-integer value '5.5'")
    p.write_text("\n")
    with pytest.raises(FormatError) as exc:
        read_index_list(p)
    check_error(exc, p, None, "empty index list")
