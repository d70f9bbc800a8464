"""VolumeMesh helpers: signed volumes in frankmj's node-order convention, id mapping, reorienting."""

from __future__ import annotations

import numpy as np
import pytest

from converter.io import VolumeMesh, ids_to_indices, reoriented, signed_volumes, signed_volumes_sign
from converter.io.volume import VTK_WEDGE_FROM_FRANKMJ

CUBE = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], float)


def _mesh(nodes, **cells) -> VolumeMesh:
    cells = {k: np.asarray(v, dtype=np.int64) for k, v in cells.items()}
    return VolumeMesh(nodes=np.asarray(nodes, float), cells=cells,
                      cell_ids={k: np.arange(len(v)) for k, v in cells.items()},
                      node_ids=np.arange(len(nodes)))


def test_unit_volumes_and_convention():
    m = _mesh(CUBE, tet=[[0, 1, 3, 4]], pyramid=[[0, 1, 2, 3, 6]], wedge=[[0, 1, 3, 4, 5, 7]],
              hex=[list(range(8))])
    v = signed_volumes(m)
    assert v["tet"][0] == pytest.approx(1 / 6)
    assert v["pyramid"][0] == pytest.approx(1 / 3)
    assert v["wedge"][0] == pytest.approx(0.5)
    assert v["hex"][0] == pytest.approx(1.0)
    assert m.n_cells() == 4 and m.counts() == {"tet": 1, "pyramid": 1, "wedge": 1, "hex": 1}


def test_trilinear_hex_volume_is_exact():
    x = CUBE.copy()
    x[6, 2] = 2.0  # z = zeta (1 + xi eta): volume 1 + 1/4
    assert signed_volumes(_mesh(x, hex=[list(range(8))]))["hex"][0] == pytest.approx(1.25, rel=1e-14)


def test_signs_and_reorient():
    flat = CUBE * [1, 1, 0]
    nodes = np.vstack([CUBE, flat])
    m = _mesh(nodes, hex=[list(range(8)), [4, 5, 6, 7, 0, 1, 2, 3], list(range(8, 16))],
              wedge=[[0, 1, 3, 4, 5, 7], [0, 3, 1, 4, 7, 5]], tet=[[0, 1, 3, 4], [0, 3, 1, 4]],
              pyramid=[[0, 1, 2, 3, 6], [0, 3, 2, 1, 6]])
    s = signed_volumes_sign(m)
    assert s["hex"].tolist() == [1, -1, 0]
    assert s["wedge"].tolist() == s["tet"].tolist() == s["pyramid"].tolist() == [1, -1]
    fixed, flipped = reoriented(m)
    assert flipped["hex"].tolist() == [False, True, False]
    for kind, signs in signed_volumes_sign(fixed).items():
        assert (signs >= 0).all(), kind
    np.testing.assert_allclose(signed_volumes(fixed)["hex"][:2], [1, 1])
    # the original is untouched
    assert signed_volumes_sign(m)["hex"].tolist() == [1, -1, 0]


def test_vtk_wedge_is_the_mirror_image():
    w = np.array([[0, 1, 3, 4, 5, 7]])
    m = _mesh(CUBE, wedge=w[:, list(VTK_WEDGE_FROM_FRANKMJ)])
    assert signed_volumes(m)["wedge"][0] == pytest.approx(-0.5)


def test_ids_to_indices():
    node_ids = np.array([10, 3, 7, 100])
    np.testing.assert_array_equal(ids_to_indices([[3, 100], [10, 5]], node_ids), [[1, 3], [0, -1]])
    np.testing.assert_array_equal(ids_to_indices([1, 2], np.zeros(0, int)), [-1, -1])
