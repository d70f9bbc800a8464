"""Tongue-bone contact patches (converter.mjcf.contacts)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from converter.mjcf import contacts as mc
from converter.mjcf import writer


def _has_writer_field() -> bool:
    return "contacts" in {f.name for f in dataclasses.fields(writer.WriterOptions)}


@pytest.fixture(scope="module")
def jht_contacts(jht_template, tmp_path_factory):
    """(template, compiled model, contact report) of the jaw-hyoid-tongue model with patches."""
    from converter.mjcf.export import _write_obj

    opts = writer.WriterOptions(contacts=False) if _has_writer_field() else writer.WriterOptions()
    spec, index = writer.build_spec(jht_template, opts)
    report = mc.add_tongue_contacts(spec, jht_template, index.notes)
    assets = tmp_path_factory.mktemp("contact_assets")
    for part in jht_template.rigid.values():
        _write_obj(assets / f"{part.name}.obj", part.mesh.vertices, part.mesh.faces)
    spec.meshdir = str(assets)
    return jht_template, spec.compile(), report, index


def _patch_ids(m: mujoco.MjModel, bone: str) -> list[int]:
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or "" for i in range(m.ngeom)]
    return [i for i, n in enumerate(names) if n.startswith(f"{bone}_contact")]


def _hull_vertices(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> np.ndarray:
    """World positions of a mesh geom's vertices."""
    k = m.geom_dataid[g]
    v = m.mesh_vert[m.mesh_vertadr[k]: m.mesh_vertadr[k] + m.mesh_vertnum[k]]
    return v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]


def test_patches_on_bone_bodies_with_contact_bits(jht_contacts):
    _, m, report, index = jht_contacts
    jaw = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "jaw")
    mx, jw = _patch_ids(m, "maxilla"), _patch_ids(m, "jaw")
    assert len(mx) == report.n_geoms["maxilla"] > 100 and len(jw) == report.n_geoms["jaw"] > 100
    assert (m.geom_bodyid[mx] == 0).all() and (m.geom_bodyid[jw] == jaw).all()
    ids = mx + jw
    assert (m.geom_type[ids] == mujoco.mjtGeom.mjGEOM_MESH).all()
    assert (m.geom_contype[ids] == 0).all() and (m.geom_conaffinity[ids] == mc.CONTACT_TONGUE).all()
    assert (m.geom_condim[ids] == 1).all() and (m.geom_group[ids] == mc.PATCH_GROUP).all()
    f = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, "tongue")
    assert m.flex_contype[f] == mc.CONTACT_TONGUE and m.flex_conaffinity[f] == 0 and m.flex_condim[f] == 1
    assert m.flex_selfcollide[f] == mujoco.mjtFlexSelf.mjFLEXSELF_NONE
    # the patches touch only the tongue: no bit in common with the bite stops or each other
    others = [i for i in range(m.ngeom) if i not in set(ids)]
    assert not (m.geom_contype[others] & mc.CONTACT_TONGUE).any()
    assert sum("contacts: tongue-" in n for n in index.notes) == 2


def test_patches_near_the_tongue(jht_contacts):
    t, m, _, _ = jht_contacts
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    nodes, faces = mc.soft_surface(t, "tongue")
    opts = mc.ContactOptions()
    for bone in ("maxilla", "jaw"):
        ids = _patch_ids(m, bone)
        verts = [_hull_vertices(m, d, g) for g in ids]
        dist, _ = mc.distance_to_surface(np.concatenate(verts), nodes, faces, cutoff=0.05, exact_below=0.003)
        near = np.array([s.min() for s in np.split(dist, np.cumsum([len(v) for v in verts])[:-1])])
        assert near.max() < opts.reach + opts.patch_size, bone
        assert near.min() > opts.clearance - 1e-4, bone  # hull corners: at most the thickness' slant closer


def test_no_tongue_vertex_starts_in_contact(jht_contacts):
    t, m, _, index = jht_contacts
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    f = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, "tongue")
    flex_contacts = [i for i in range(d.ncon) if f in d.contact[i].flex]
    assert flex_contacts == []
    # geometric check: no flex vertex inside any patch hull inflated by the vertex radius
    radius = float(m.flex_radius[f])
    p = d.flexvert_xpos
    inside = np.zeros(len(p), bool)
    for g in _patch_ids(m, "maxilla") + _patch_ids(m, "jaw"):
        hull = ConvexHull(_hull_vertices(m, d, g))
        inside |= (p @ hull.equations[:, :3].T + hull.equations[:, 3] <= radius).all(axis=1)
    bodies = np.array(index.flexes["tongue"]["vertex_bodies"])
    assert not inside[np.char.startswith(bodies, "tongue_v")].any()  # free vertices
    assert inside.sum() == 0  # and the jaw-attached ones, which the attachment exclusion keeps clear


def _block(spec: mujoco.MjSpec, n: int, h: float, z0: float) -> mujoco.MjsFlex:
    """An n^3-node cube of tets (h m spacing, bottom at z0) with free 3-slide vertex bodies."""
    grid = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pts = grid * h + [0.0, 0.0, z0]
    idx = {tuple(g): i for i, g in enumerate(grid)}
    kuhn = ((1, 3, 7), (1, 5, 7), (2, 3, 7), (2, 6, 7), (4, 5, 7), (4, 6, 7))  # corners 0..7 as bit masks
    tets = []
    for c in np.stack(np.meshgrid(*[np.arange(n - 1)] * 3, indexing="ij"), -1).reshape(-1, 3):
        corner = [idx[tuple(c + [(k >> 0) & 1, (k >> 1) & 1, (k >> 2) & 1])] for k in range(8)]
        for a, b, e in kuhn:
            t = [corner[0], corner[a], corner[b], corner[e]]
            v = np.dot(np.cross(pts[t[1]] - pts[t[0]], pts[t[2]] - pts[t[0]]), pts[t[3]] - pts[t[0]])
            tets.append(t if v > 0 else [t[0], t[2], t[1], t[3]])
    names = []
    for i, q in enumerate(pts):
        b = spec.worldbody.add_body(name=f"b{i}", pos=q.tolist(), explicitinertial=True, mass=1e-3,
                                    ipos=[0, 0, 0], inertia=[1e-9] * 3)
        for ax in np.eye(3):
            b.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE, axis=ax.tolist())
        names.append(b.name)
    flex = spec.add_flex(name="block", dim=3, radius=5e-4, vertbody=names, vert=[0.0] * (3 * len(pts)),
                         elem=np.ravel(tets).tolist(), young=5e3, poisson=0.45, damping=0.01)
    flex.elastic3d = 1
    return flex


def _push_block_onto_plate(contact: bool) -> float:
    """Lowest block vertex z (m) after 0.4 s of strong gravity onto a patch-covered plate at z=0."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.005
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    spec.option.gravity = [0.0, 0.0, -100.0]
    flex = _block(spec, 3, 0.005, 0.002)
    opts = mc.ContactOptions()
    # a 30 mm square plate, triangulated at 1.5 mm, normal +z, centred under the block
    s = np.linspace(-0.01, 0.02, 21)
    X, Y = np.meshgrid(s, s, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    k = np.arange(20)[:, None] * 21 + np.arange(20)[None, :]
    F = np.concatenate([np.stack([k, k + 21, k + 22], -1).reshape(-1, 3),
                        np.stack([k, k + 22, k + 1], -1).reshape(-1, 3)])
    patches = mc.build_patches(V, F, np.arange(len(F)), opts)
    mc.add_patch_geoms(spec, spec.worldbody, "plate", patches, opts)
    if contact:
        mc.configure_flex(flex, opts)
    else:
        flex.contype = flex.conaffinity = 0
    m = spec.compile()
    d = mujoco.MjData(m)
    for _ in range(80):
        mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all()
    return float(d.flexvert_xpos[:, 2].min())


def test_flex_pushed_against_patch_does_not_pass():
    assert _push_block_onto_plate(contact=False) < -0.05  # control: it falls through without contact
    z = _push_block_onto_plate(contact=True)
    assert z > -1e-4  # rests on the plate (vertex radius 0.5 mm): at most 0.1 mm into it


def test_build_patches_follow_a_curved_surface():
    """Patches on a concave cylinder (R = 15 mm, like the palate vault) stay within the sagitta."""
    opts = mc.ContactOptions()
    R = 0.015
    a = np.linspace(-0.8, 0.8, 25)
    y = np.linspace(0.0, 0.02, 15)
    A, Y = np.meshgrid(a, y, indexing="ij")
    V = np.stack([R * np.sin(A).ravel(), Y.ravel(), R - R * np.cos(A).ravel()], 1)  # trough, axis y
    k = np.arange(24)[:, None] * 15 + np.arange(14)[None, :]
    F = np.concatenate([np.stack([k, k + 16, k + 1], -1).reshape(-1, 3),  # wound: normals face the axis
                        np.stack([k, k + 15, k + 16], -1).reshape(-1, 3)])
    patches = mc.build_patches(V, F, np.arange(len(F)), opts)
    assert sum(len(p.faces) for p in patches) == len(F)
    centre = np.array([0.0, 0.0, R])
    for p in patches:
        surf = p.points[: len(p.points) // 2]  # the patch's own vertices; the rest lie behind them
        behind = p.points[len(p.points) // 2:]
        assert np.allclose(np.linalg.norm((surf - centre)[:, [0, 2]], axis=1), R)
        assert (np.linalg.norm((behind - centre)[:, [0, 2]], axis=1) > R).all()  # slab extends into the bone
        assert p.normal @ (centre - surf.mean(0)) > 0  # normal faces the oral side (the axis)
        # the hull bulges toward the axis by the chord sagitta: below 0.5 mm for 4 mm patches
        mid = 0.5 * (surf[:, None] + surf[None, :]).reshape(-1, 3)
        assert R - np.linalg.norm((mid - centre)[:, [0, 2]], axis=1).min() < 5e-4


@pytest.mark.skipif(not _has_writer_field(), reason="writer does not call add_tongue_contacts yet")
def test_writer_adds_contacts_by_default(jht_template):
    spec, index = writer.build_spec(jht_template, writer.WriterOptions())
    names = [g.name for g in spec.geoms if g.name.endswith("_contact0")]
    assert sorted(names) == ["jaw_contact0", "maxilla_contact0"]
    spec_off, _ = writer.build_spec(jht_template, writer.WriterOptions(contacts=False))
    assert not [g.name for g in spec_off.geoms if "_contact" in g.name]
