"""Tests of converter.quality: analytic elements, invariances, the real FRANK tongue mesh."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from converter import quality as Q
from converter.data import fetch, local_root
from converter.errors import DataError, InputError

S3 = np.sqrt(3.0)

UNIT_CUBE = np.array(
    [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], dtype=float
)
REGULAR_TET = np.array([(0, 0, 0), (1, 0, 0), (0.5, S3 / 2, 0), (0.5, S3 / 6, np.sqrt(2 / 3))])
_TRI = np.array([(0, 0, 0), (1, 0, 0), (0.5, S3 / 2, 0)])
IDEAL_WEDGE = np.vstack([_TRI, _TRI + (0, 0, 1)])
IDEAL_PYRAMID = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0.5, 0.5, 1 / np.sqrt(2))])

IDEAL = {"tet": REGULAR_TET, "pyramid": IDEAL_PYRAMID, "wedge": IDEAL_WEDGE, "hex": UNIT_CUBE}


def one(kind: str, x: np.ndarray) -> Q.ElementQuality:
    return Q.element_quality(x, [list(range(len(x)))], kind)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


# --------------------------------------------------------------------------- analytic


@pytest.mark.parametrize("kind", Q.ELEMENT_TYPES)
def test_ideal_elements_score_one(kind: str) -> None:
    q = one(kind, IDEAL[kind])
    assert q.eta[0] == pytest.approx(1.0, abs=1e-12)
    assert q.jr[0] == pytest.approx(1.0, abs=1e-12)
    assert not q.inverted[0]
    assert np.all(q.corner_det > 0)
    assert q.corner_det.shape == (1, len(Q.CORNERS[kind]))


def test_ideal_volumes() -> None:
    assert one("hex", UNIT_CUBE).volume[0] == pytest.approx(1.0, rel=1e-14)
    assert one("tet", REGULAR_TET).volume[0] == pytest.approx(1 / (6 * np.sqrt(2)), rel=1e-14)
    assert one("wedge", IDEAL_WEDGE).volume[0] == pytest.approx(S3 / 4, rel=1e-14)
    assert one("pyramid", IDEAL_PYRAMID).volume[0] == pytest.approx(np.sqrt(2) / 6, rel=1e-14)


def test_tet_mean_ratio_closed_form() -> None:
    """Tet eta equals the textbook 12 (3V)^(2/3) / sum of squared edge lengths."""
    rng = np.random.default_rng(1)
    x = REGULAR_TET[None] + rng.normal(scale=0.25, size=(200, 4, 3))
    conn = np.arange(800).reshape(200, 4)
    nodes = x.reshape(-1, 3)
    vol = Q.element_volumes(nodes, conn, "tet")
    x = x[vol > 0]
    conn = np.arange(len(x) * 4).reshape(-1, 4)
    nodes = x.reshape(-1, 3)
    vol = vol[vol > 0]
    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    l2 = sum(((x[:, i] - x[:, j]) ** 2).sum(axis=1) for i, j in edges)
    expected = 12 * (3 * vol) ** (2 / 3) / l2
    np.testing.assert_allclose(Q.mean_ratio(nodes, conn, "tet"), expected, rtol=1e-12)
    # all four corner determinants of a tet equal 6V
    dets = Q.corner_jacobians(nodes, conn, "tet")
    np.testing.assert_allclose(dets, np.repeat(6 * vol[:, None], 4, axis=1), rtol=1e-12)


def _verdict_hex_shape(x: np.ndarray) -> float:
    """Verdict's hex_shape, written out corner by corner (reference loop, not vectorised)."""
    triples = [(0, 1, 3, 4), (1, 2, 0, 5), (2, 3, 1, 6), (3, 0, 2, 7),
               (4, 7, 5, 0), (5, 4, 6, 1), (6, 5, 7, 2), (7, 6, 4, 3)]
    best = 1.0
    for c, a, b, d in triples:
        xi, et, ze = x[a] - x[c], x[b] - x[c], x[d] - x[c]
        det = float(np.dot(xi, np.cross(et, ze)))
        if det <= 1e-30:
            return 0.0
        best = min(best, 3 * det ** (2 / 3) / (xi @ xi + et @ et + ze @ ze))
    return best


def test_hex_matches_verdict_reference_loop() -> None:
    rng = np.random.default_rng(2)
    x = UNIT_CUBE[None] + rng.normal(scale=0.2, size=(300, 8, 3))
    conn = np.arange(2400).reshape(300, 8)
    eta = Q.mean_ratio(x.reshape(-1, 3), conn, "hex")
    ref = np.array([_verdict_hex_shape(e) for e in x])
    np.testing.assert_allclose(eta, ref, rtol=1e-12, atol=1e-15)
    assert (ref == 0).any() and (ref > 0).any()  # both branches exercised


def test_sheared_hex_by_hand() -> None:
    """Top face shifted by s along x: every corner has A = [e1, e2, (s,0,1)] up to sign."""
    s = 1.0
    x = UNIT_CUBE + np.where(UNIT_CUBE[:, 2:] > 0, [s, 0, 0], 0)
    q = one("hex", x)
    assert q.eta[0] == pytest.approx(3 / (3 + s**2), rel=1e-14)  # 0.75
    assert q.jr[0] == pytest.approx(1.0)
    assert q.volume[0] == pytest.approx(1.0, rel=1e-14)


def test_hex_with_one_raised_node_by_hand() -> None:
    """Node O (index 6) raised to z=2. Corner O: A=[(0,-1,-1), (-1,0,-1), (0,0,-2)], det 2,
    ||A||² 8, so eta = 3·2^(2/3)/8; corner dets are 1 (I J L M), 2 (K, O) and 1 (N, P), JR = 1/2;
    the trilinear map is z = ζ(1 + ξη), volume 1 + 1/4."""
    x = UNIT_CUBE.copy()
    x[6, 2] = 2.0
    q = one("hex", x)
    assert q.eta[0] == pytest.approx(3 * 2 ** (2 / 3) / 8, rel=1e-14)
    np.testing.assert_allclose(q.corner_det[0], [1, 1, 2, 1, 1, 1, 2, 1], rtol=1e-14)
    assert q.jr[0] == pytest.approx(0.5)
    assert q.volume[0] == pytest.approx(1.25, rel=1e-14)


@pytest.mark.parametrize("kind", Q.ELEMENT_TYPES)
def test_flattened_element_scores_zero(kind: str) -> None:
    x = IDEAL[kind].copy()
    x[:, 2] = 0.0
    x += 1e-3  # a translation so round-off is not exactly zero everywhere
    q = one(kind, x)
    assert q.eta[0] == 0.0
    assert q.inverted[0]
    assert q.volume[0] == pytest.approx(0.0, abs=1e-12)


def test_nearly_flat_hex_is_small_but_valid() -> None:
    t = 1e-3
    q = one("hex", UNIT_CUBE * [1, 1, t])
    assert q.eta[0] == pytest.approx(3 * t ** (2 / 3) / (2 + t * t), rel=1e-12)  # 0.015
    assert not q.inverted[0]


@pytest.mark.parametrize(
    ("kind", "node", "where"),
    [
        ("hex", 4, (0, 0, -1)),
        ("wedge", 3, (0, 0, -1)),
        ("pyramid", 4, (0.5, 0.5, -0.5)),
        ("tet", 3, (0.5, 0.3, -0.5)),
    ],
)
def test_inverted_element(kind: str, node: int, where: tuple[float, float, float]) -> None:
    x = IDEAL[kind].copy()
    x[node] = where
    q = one(kind, x)
    assert q.inverted[0]
    assert q.eta[0] == 0.0
    assert q.jr[0] < 0
    assert (q.corner_det[0] < 0).any()
    assert Q.mesh_quality(x, {kind: [list(range(len(x)))]}).n_inverted == 1


def test_partly_inverted_hex_jr_is_min_over_max() -> None:
    x = UNIT_CUBE.copy()
    x[4] = (0, 0, -1)  # corner M: det[(0,1,2),(1,0,2),(0,0,1)] = -1
    q = one("hex", x)
    d = q.corner_det[0]
    assert d[4] == pytest.approx(-1.0)
    assert q.jr[0] == pytest.approx(d.min() / d.max())


def test_wholly_inverted_elements_have_jr_minus_one() -> None:
    x = REGULAR_TET[[1, 0, 2, 3]]  # mirrored node order: all four corners negative
    q = one("tet", x)
    assert q.jr[0] == -1.0 and q.eta[0] == 0.0 and q.inverted[0]
    assert q.volume[0] < 0


@pytest.mark.parametrize("kind", Q.ELEMENT_TYPES)
def test_invariance_rotation_translation_scaling(kind: str) -> None:
    rng = np.random.default_rng(3)
    n = 50
    k = Q.NODES_PER_TYPE[kind]
    x = IDEAL[kind][None] + rng.normal(scale=0.08, size=(n, k, 3))
    conn = np.arange(n * k).reshape(n, k)
    nodes = x.reshape(-1, 3)
    base = Q.element_quality(nodes, conn, kind)
    assert (base.eta > 0).all() and (base.eta < 1).all()
    for _ in range(3):
        r = random_rotation(rng)
        scale = float(rng.uniform(1e-3, 1e3))
        moved = scale * nodes @ r.T + rng.normal(size=3)
        q = Q.element_quality(moved, conn, kind)
        np.testing.assert_allclose(q.eta, base.eta, rtol=1e-9)
        np.testing.assert_allclose(q.jr, base.jr, rtol=1e-9)
        np.testing.assert_allclose(q.volume, base.volume * scale**3, rtol=1e-9)


def test_hex_reflection_with_renumbering_is_invariant() -> None:
    rng = np.random.default_rng(4)
    x = UNIT_CUBE[None] + rng.normal(scale=0.1, size=(40, 8, 3))
    conn = np.arange(320).reshape(40, 8)
    nodes = x.reshape(-1, 3)
    mirrored = nodes * [1, 1, -1]
    swapped = conn[:, [4, 5, 6, 7, 0, 1, 2, 3]]  # top <-> bottom keeps the element positive
    np.testing.assert_allclose(
        Q.mean_ratio(mirrored, swapped, "hex"), Q.mean_ratio(nodes, conn, "hex"), rtol=1e-12
    )


def test_hex_volume_planar_faces_frustum() -> None:
    """A square frustum has planar faces: trilinear volume = h/3 (a² + ab + b²) = 6-tet split."""
    a, b, h = 2.0, 1.0, 1.5
    lo = np.array([(0, 0), (a, 0), (a, a), (0, a)]) - a / 2
    hi = np.array([(0, 0), (b, 0), (b, b), (0, b)]) - b / 2
    x = np.vstack([np.c_[lo, np.zeros(4)], np.c_[hi, np.full(4, h)]])
    vol = one("hex", x).volume[0]
    assert vol == pytest.approx(h / 3 * (a * a + a * b + b * b), rel=1e-14)
    tets = [(0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6)]
    assert Q.element_volumes(x, tets, "tet").sum() == pytest.approx(vol, rel=1e-13)


def test_pyramid_volume_is_mean_of_two_splits() -> None:
    rng = np.random.default_rng(5)
    x = IDEAL_PYRAMID + rng.normal(scale=0.1, size=(5, 3))  # warped base
    split1 = Q.element_volumes(x, [(0, 1, 2, 4), (0, 2, 3, 4)], "tet").sum()
    split2 = Q.element_volumes(x, [(0, 1, 3, 4), (1, 2, 3, 4)], "tet").sum()
    assert abs(split1 - split2) > 1e-4
    assert one("pyramid", x).volume[0] == pytest.approx((split1 + split2) / 2, rel=1e-13)


def test_wedge_volume_planar_is_three_tets() -> None:
    rng = np.random.default_rng(6)
    x = IDEAL_WEDGE.copy()
    x[3:] = x[3:] * 0.7 + rng.normal(scale=0.05, size=3)  # scaled, shifted top triangle: planar quads
    x[3:, 2] = 1.0
    tets = [(0, 1, 2, 3), (1, 2, 3, 4), (2, 3, 4, 5)]
    assert one("wedge", x).volume[0] == pytest.approx(Q.element_volumes(x, tets, "tet").sum(), rel=1e-12)


# --------------------------------------------------------------------------- report / API


def test_mixed_mesh_report_and_json() -> None:
    offsets = {"tet": 0.0, "pyramid": 5.0, "wedge": 10.0, "hex": 15.0}
    nodes, cells, start = [], {}, 0
    for kind in ("hex", "tet", "wedge", "pyramid"):  # insertion order must not matter
        x = IDEAL[kind] + (offsets[kind], 0, 0)
        nodes.append(x)
        cells[kind] = np.arange(start, start + len(x))[None]
        start += len(x)
    nodes_a = np.vstack(nodes)
    bad = UNIT_CUBE * [1, 1, 0.5] + (20, 0, 0)
    nodes_a = np.vstack([nodes_a, bad])
    cells["hex"] = np.vstack([cells["hex"], np.arange(start, start + 8)[None]])
    r = Q.mesh_quality(nodes_a, cells)
    assert r.n_elements == 5
    assert r.counts == {"tet": 1, "pyramid": 1, "wedge": 1, "hex": 2}
    # concatenation order: tet, pyramid, wedge, hex
    np.testing.assert_allclose(r.eta, [1, 1, 1, 1, 3 * 0.5 ** (2 / 3) / 2.25], rtol=1e-12)
    assert r.eta_min == pytest.approx(3 * 0.5 ** (2 / 3) / 2.25)
    assert r.n_eta_lt_0_1 == 0 and r.n_inverted == 0 and r.jr_min == pytest.approx(1.0)
    assert r.volume == pytest.approx(1 / (6 * np.sqrt(2)) + np.sqrt(2) / 6 + S3 / 4 + 1 + 0.5)
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["counts"]["hex"] == 2 and d["per_type"]["hex"]["n"] == 2


def test_empty_and_bad_input() -> None:
    r = Q.mesh_quality(UNIT_CUBE, {"hex": np.zeros((0, 8), int)})
    assert r.n_elements == 0 and np.isnan(r.eta_mean)
    json.dumps(r.to_dict(), allow_nan=False)
    with pytest.raises(InputError):
        Q.mesh_quality(UNIT_CUBE, {"quad": [[0, 1, 2, 3]]})
    with pytest.raises(InputError):
        Q.mesh_quality(UNIT_CUBE, {"hex": [[0, 1, 2, 3]]})
    with pytest.raises(InputError):
        Q.mesh_quality(UNIT_CUBE, {"hex": [list(range(1, 9))]})
    with pytest.raises(InputError):
        Q.mesh_quality(UNIT_CUBE[:, :2], {"hex": [list(range(8))]})


def test_deterministic() -> None:
    rng = np.random.default_rng(7)
    x = (UNIT_CUBE[None] + rng.normal(scale=0.2, size=(100, 8, 3))).reshape(-1, 3)
    conn = np.arange(800).reshape(100, 8)
    a, b = Q.mesh_quality(x, {"hex": conn}), Q.mesh_quality(x, {"hex": conn})
    assert a.to_dict() == b.to_dict() and np.array_equal(a.eta, b.eta)


# --------------------------------------------------------------------------- the FRANK tongue


def _fetch_or_skip(path: str) -> Path:
    try:
        return fetch(path)
    except DataError as exc:
        pytest.skip(f"ArtiSynth data unavailable: {exc}")


@pytest.fixture(scope="module")
def tongue() -> tuple[np.ndarray, np.ndarray]:
    """tongue.node (id x y z, metres, ids 1..946 in order) and tongue.elem (first 8 of 14 ints)."""
    node_rows = np.loadtxt(_fetch_or_skip("tongue3d/geometry/tongue.node"))
    assert np.array_equal(node_rows[:, 0], np.arange(1, len(node_rows) + 1))
    elem_rows = np.loadtxt(_fetch_or_skip("tongue3d/geometry/tongue.elem"), dtype=np.int64)
    assert elem_rows.shape == (740, 14)
    return node_rows[:, 1:4], elem_rows[:, :8] - 1


@pytest.fixture(scope="module")
def rest_nodes(tongue: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Rest posture tongue_rest_il01.txt: 948 rows x y z in mm, the first 946 are the tongue."""
    rows = np.loadtxt(_fetch_or_skip("jawTongue/geometry/tongue_rest_il01.txt"))
    assert rows.shape == (948, 3)
    return rows[: len(tongue[0])] / 1000.0


def test_tongue_template_quality(tongue: tuple[np.ndarray, np.ndarray]) -> None:
    nodes, hexes = tongue
    r = Q.mesh_quality(nodes, {"hex": hexes})
    assert r.n_elements == 740 and r.counts["hex"] == 740
    assert round(100 * r.eta_mean, 2) == 48.82
    assert round(r.eta_min, 3) == 0.021
    assert r.n_eta_lt_0_1 == 28
    assert round(100 * r.jr_min, 3) == 0.536
    assert r.n_inverted == 0
    assert round(r.volume * 1e6, 2) == 102.29  # cm³


def test_tongue_rest_posture_quality(tongue: tuple[np.ndarray, np.ndarray], rest_nodes: np.ndarray) -> None:
    _, hexes = tongue
    r = Q.mesh_quality(rest_nodes, {"hex": hexes})
    h = r.per_type["hex"]
    assert round(100 * r.eta_mean, 2) == 49.08
    assert round(r.eta_min, 3) == 0.0
    assert r.n_eta_lt_0_1 == 26
    assert r.n_inverted == 2
    assert np.flatnonzero(h.inverted).tolist() == [34, 404]
    assert np.round(100 * h.jr[[34, 404]], 2).tolist() == [-0.12, -0.12]
    assert round(100 * r.jr_min, 2) == -0.12
    # each inverted element has exactly one slightly negative corner
    assert ((h.corner_det[[34, 404]] < 0).sum(axis=1) == 1).all()
    # the rest posture preserves the trilinear volume (the simulation is incompressible)
    assert round(r.volume * 1e6, 2) == 102.29


def test_tongue_volume_divergence_theorem(tongue: tuple[np.ndarray, np.ndarray]) -> None:
    """Exact trilinear volume = volume enclosed by the bilinear boundary faces, and a bilinear
    quad's cone volume is the mean of its two triangulations."""
    nodes, hexes = tongue
    faces = np.array([(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)])
    quads = hexes[:, faces].reshape(-1, 4)
    keys = Counter(map(frozenset, quads.tolist()))
    boundary = np.array([q for q in quads if keys[frozenset(q.tolist())] == 1])
    assert len(boundary) == 368
    p = nodes[boundary] - nodes.mean(axis=0)

    def cone(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", a, np.cross(b, c)) / 6

    split1 = cone(p[:, 0], p[:, 1], p[:, 2]) + cone(p[:, 0], p[:, 2], p[:, 3])
    split2 = cone(p[:, 0], p[:, 1], p[:, 3]) + cone(p[:, 1], p[:, 2], p[:, 3])
    total = Q.element_volumes(nodes, hexes, "hex").sum()
    assert ((split1 + split2) / 2).sum() == pytest.approx(total, rel=1e-12)
    assert np.abs(split1 - split2).sum() / total > 1e-2  # the boundary faces are far from planar


def test_tongue_tet_oracle(tongue: tuple[np.ndarray, np.ndarray]) -> None:
    """The 6-tet split of the tongue (oracle): all tets positive, JR 1, conforming.

    Its total volume is NOT the trilinear hex volume to 1e-9 (measured: +6.83e-4 relative).
    Two effects: (1) the hexes' faces are not planar, so any triangulated surface misses the
    bilinear one (the tet mesh's boundary surface, oriented outward from the hex faces, encloses
    -6.03e-4 relative to the trilinear total); (2) in 22 distorted hexes a tet that would be
    inverted for the chosen diagonal was stored with flipped order, so two tets sit on the same
    side of a shared face and overlap (42 such face pairs; e.g. in hex 44, tets K O M N and
    K N I M both lie on the same side of triangle K N M), adding about +1.29e-3.
    """
    root = local_root()
    path = None if root is None else root / "oracle" / "tongue_tets.txt"
    if path is None or not path.is_file():
        pytest.skip("oracle/tongue_tets.txt needs FRANKMJ_ARTISYNTH_DIR with the oracle folder")
    rows = np.loadtxt(path, dtype=np.int64, comments="#")
    assert rows.shape == (4440, 5)
    nodes, hexes = tongue
    tets, parent = rows[:, :4], rows[:, 4]
    # every tet uses nodes of its parent hex, six tets per hex
    assert (np.sort(hexes[parent], axis=1)[:, None, :] == tets[:, :, None]).any(axis=2).all()
    assert np.bincount(parent).tolist() == [6] * 740
    r = Q.mesh_quality(nodes, {"tet": tets})
    t = r.per_type["tet"]
    assert r.n_inverted == 0 and (t.volume > 0).all()
    np.testing.assert_allclose(t.jr, 1.0, rtol=1e-9)
    # conforming: every triangle shared by at most two tets; 2 boundary triangles per boundary quad
    tri_faces = np.array([(0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2)])
    tris = tets[:, tri_faces].reshape(-1, 3)
    counts = Counter(map(frozenset, tris.tolist()))
    assert max(counts.values()) == 2
    assert sum(v == 1 for v in counts.values()) == 2 * 368
    # shared faces seen with the same orientation from both tets: the tets overlap there
    first = np.argmin(tris, axis=1)[:, None]
    rolled = np.take_along_axis(tris, (first + np.arange(3)) % 3, axis=1)  # min node first
    oriented = Counter(map(tuple, rolled.tolist()))
    same_side = {f for f, n in oriented.items() if n == 2}
    assert len(same_side) == 42
    on_same_side = np.array([tuple(f) in same_side for f in rolled.tolist()]).reshape(-1, 4)
    overlapping_hexes = set(parent[on_same_side.any(axis=1)].tolist())
    assert len(overlapping_hexes) == 22 and 44 in overlapping_hexes
    hex_total = Q.element_volumes(nodes, hexes, "hex").sum()
    rel = r.volume / hex_total - 1
    assert 1e-4 < rel < 1e-3
