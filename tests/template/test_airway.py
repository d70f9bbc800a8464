"""Airway skinning (thesis eq. 2.7) and the geometry helpers it uses (converter.geometry, template.embed)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from converter.data import fetch
from converter.errors import DataError
from converter.geometry import closest_point_on_triangles, closest_points_on_mesh
from converter.io.surface import read_surface
from converter.template import airway, embed
from converter.template.model import Material, Provenance, RigidPart, SoftPart, SurfaceMesh, Template

needs_data = pytest.mark.skipif(not os.environ.get("FRANKMJ_ARTISYNTH_DIR"), reason="needs the local ArtiSynth library")


def box_mesh(lo: np.ndarray, hi: np.ndarray) -> SurfaceMesh:
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    return SurfaceMesh(v, f)


def rigid(name: str, mesh: SurfaceMesh, pose: np.ndarray | None = None) -> RigidPart:
    return RigidPart(name, mesh, False, 1.0, mesh.vertices.mean(0), np.eye(3),
                     np.eye(4) if pose is None else pose, Provenance((), "m"))


def two_boxes(pose_b: np.ndarray | None = None) -> Template:
    a = box_mesh(np.array([-0.02, -0.01, -0.01]), np.array([-0.01, 0.01, 0.01]))
    b = box_mesh(np.array([0.01, -0.01, -0.01]), np.array([0.02, 0.01, 0.01]))
    return Template("boxes", rigid={"jaw": rigid("jaw", a), "maxilla": rigid("maxilla", b, pose_b)})


def test_weights_formula() -> None:
    w = airway.skin_weights(np.array([[1.0, 2.0], [3.0, 3.0], [0.0, 1.0]]))
    assert np.allclose(w[0], np.array([1.0, 0.25]) / 1.25)
    assert np.allclose(w[1], [0.5, 0.5])
    assert w[2, 0] > 1 - 1e-9


def test_two_boxes_weights() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [-0.005, 0.0, 0.0], [0.008, 0.0, 0.0], [0.0, 0.0, 0.05]])
    skin = airway.build_airway(two_boxes(), mesh=SurfaceMesh(pts, np.zeros((0, 3), int)))
    w = skin.weights
    assert skin.masters == ["jaw", "maxilla"] and skin.embeddings == {}
    assert np.allclose(w.sum(1), 1.0)
    assert np.allclose(w[0], [0.5, 0.5]) and np.allclose(w[3], [0.5, 0.5])  # equidistant
    assert w[1, 0] > w[1, 1] and w[2, 1] > w[2, 0]  # nearest master dominates
    # d = (5, 15) mm -> w = (1, 1/9) / (10/9)
    assert np.allclose(w[1], [0.9, 0.1])


def test_invariance_under_rigid_motion() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.03, 0.03, (50, 3))
    base = airway.build_airway(two_boxes(), mesh=SurfaceMesh(pts, np.zeros((0, 3), int))).weights
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.1, -0.2, 0.05]
    tpl = two_boxes()
    for part in tpl.rigid.values():
        part.pose = T  # the whole scene moved; meshes stay body-local
    moved = airway.build_airway(tpl, mesh=SurfaceMesh(pts @ R.T + T[:3, 3], np.zeros((0, 3), int))).weights
    assert np.allclose(base, moved, atol=1e-12)


def test_pose_is_used_and_subset_of_masters() -> None:
    shift = np.eye(4)
    shift[0, 3] = 0.1  # maxilla box moved far away
    pts = np.array([[0.011, 0.0, 0.0]])  # would be on the unmoved maxilla box
    w = airway.build_airway(two_boxes(shift), mesh=SurfaceMesh(pts, np.zeros((0, 3), int))).weights
    assert w[0, 0] > 0.9
    only = airway.build_airway(two_boxes(), masters=("maxilla", "tongue"), mesh=SurfaceMesh(pts, np.zeros((0, 3), int)))
    assert only.masters == ["maxilla"] and np.allclose(only.weights, 1.0)
    with pytest.raises(DataError):
        airway.build_airway(two_boxes(), masters=("tongue",), mesh=SurfaceMesh(pts, np.zeros((0, 3), int)))


def test_soft_master_embedding() -> None:
    nodes = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]], float)
    soft = SoftPart("tongue", nodes, {"tet": np.array([[0, 1, 2, 3]])}, Material("linear", 1040.0), Provenance((), "m"))
    tpl = two_boxes()
    tpl.soft["tongue"] = soft
    pts = np.array([[0.002, 0.002, 0.002], [0.002, 0.002, -0.004]])
    skin = airway.build_airway(tpl, mesh=SurfaceMesh(pts, np.zeros((0, 3), int)))
    assert skin.masters == ["jaw", "maxilla", "tongue"]
    e_in, e_out = skin.embeddings["tongue"]
    assert np.allclose(e_in.rest, pts[0]) and np.allclose(e_in.weights @ nodes[e_in.nodes], pts[0])
    assert skin.weights[0, 2] > 0.999  # inside the tongue: bound to it
    assert np.allclose(e_out.rest, [0.002, 0.002, 0.0]) and (e_out.weights >= 0).all()
    assert np.allclose(e_out.weights @ nodes[e_out.nodes], e_out.rest)


def test_closest_points_match_brute_force() -> None:
    rng = np.random.default_rng(0)
    v = rng.normal(size=(40, 3))
    f = rng.integers(0, 40, (60, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    p = rng.normal(size=(200, 3)) * 2
    _, d, _ = closest_points_on_mesh(p, v, f)
    # brute force: dense sampling bound plus the exact routine on every triangle
    q = closest_point_on_triangles(p[:, None], v[f][None, :, 0], v[f][None, :, 1], v[f][None, :, 2])
    brute = np.linalg.norm(q - p[:, None], axis=2).min(1)
    assert np.allclose(d, brute)
    bary = rng.dirichlet(np.ones(3), (len(f), 50))
    samples = np.einsum("fsk,fkj->fsj", bary, v[f]).reshape(-1, 3)
    assert (d <= np.linalg.norm(p[:, None] - samples[None], axis=2).min(1) + 1e-12).all()


def test_shape_functions_partition_of_unity() -> None:
    rng = np.random.default_rng(1)
    for kind in ("tet", "wedge", "hex"):
        xi = rng.uniform(-0.3, 0.3, (20, 3)) + (0.3 if kind != "hex" else 0.0)
        n = embed.shape_functions(kind, xi)
        assert np.allclose(n.sum(1), 1.0) and np.allclose(embed.shape_derivatives(kind, xi).sum(1), 0.0)


@needs_data
def test_read_airway_obj() -> None:
    m = read_surface(fetch(airway.AIRWAY_OBJ))  # texture seams must not split vertices
    assert m.vertices.shape == (8064, 3) and m.faces.shape == (15315, 3)  # notes §6
    assert np.allclose(m.vertices.min(0), [0.034, -0.0256, 0.041], atol=1e-3)


@needs_data
@pytest.mark.slow
def test_real_airway_skin() -> None:
    from converter.template.face import build_face
    from converter.template.palate import build_soft_palate

    def bone(name: str, path: str) -> RigidPart:
        return rigid(name, read_surface(fetch(path)))

    tpl = Template("t", rigid={
        "jaw": bone("jaw", "jawTongue/geometry/ubcjaw_symmetric_teethsmoothed.obj"),
        "maxilla": bone("maxilla", "jawTongue/geometry/ubcmaxilla_symmetric_teethsmoothed.obj"),
    })
    tpl.soft.update(build_face().soft)
    tpl.soft.update(build_soft_palate().soft)
    skin = airway.build_airway(tpl)
    w, v = skin.weights, skin.mesh.vertices
    assert skin.masters == ["jaw", "maxilla", "soft_palate", "face"] and w.shape == (8064, 4)
    assert np.allclose(w.sum(1), 1.0) and (w > 0).all()
    assert len(skin.embeddings["face"]) == 8064 and len(skin.embeddings["soft_palate"]) == 8064
    dom = w.argmax(1)
    lips = v[:, 0] < 0.05  # the lip / face opening (notes §6: boundary loop at x ~ 0.056 m)
    assert (dom[lips] == 3).mean() > 0.9
    # vertices on the soft palate (within 0.5 mm of its FEM) follow it
    rest = np.array([e.rest for e in skin.embeddings["soft_palate"]])
    near = np.linalg.norm(rest - v, axis=1) < 5e-4
    assert near.sum() > 100 and (dom[near] == 2).mean() > 0.9
