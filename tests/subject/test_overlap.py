"""Target orientation, the overlap of partial organs, carried surfaces and rigid mass properties."""

from __future__ import annotations

import numpy as np
import pytest

from converter.registration.meshes import TriangleSurface
from converter.registration.proximity import TriangleMeshIndex, vertex_normals
from converter.registration.shapes import sphere_surface
from converter.subject.overlap import find_overlap, orient_like


def _agreement(target: TriangleSurface, nodes: np.ndarray, faces: np.ndarray) -> float:
    cp = TriangleMeshIndex(nodes, faces).query(target.vertices)
    return float(np.mean(np.einsum("ij,ij->i", vertex_normals(target.vertices, target.faces), cp.normal) > 0.5))


def test_orient_like_fixes_mixed_and_reversed_winding():
    v, f = sphere_surface(0.02, (0.0, 0.0, 0.0), 3)
    tv, tf = sphere_surface(0.021, (0.001, 0.0, 0.0), 3)
    rng = np.random.default_rng(0)
    tf = tf[:, ::-1].copy()  # reversed ...
    some = rng.random(len(tf)) < 0.2
    tf[some] = tf[some][:, ::-1]  # ... and 20 % of the faces the other way round
    out, flipped, changed = orient_like(TriangleSurface(tv, tf), v, f)
    assert flipped == 1 and changed == len(tf) - some.sum()
    assert _agreement(out, v, f) > 0.95
    again, flipped, changed = orient_like(out, v, f)
    assert flipped == 0 and changed == 0 and np.array_equal(again.faces, out.faces)


def test_overlap_of_a_hemisphere_and_a_sphere():
    """Template: an open upper hemisphere. Subject: the whole sphere (it reaches where the template
    does not) plus a separate blob: only the upper half of the sphere has a counterpart."""
    v, f = sphere_surface(0.02, (0.0, 0.0, 0.0), 3)
    upper = f[v[f].mean(axis=1)[:, 2] > 0]
    sv, sf = sphere_surface(0.0205, (0.0, 0.0, 0.0), 3)
    bv, bf = sphere_surface(0.005, (0.0, 0.0, 0.04), 2)
    target = TriangleSurface(np.vstack([sv, bv]), np.vstack([sf, bf + len(sv)]))
    ov = find_overlap(v, upper, target, distance_mm=3.0)
    assert ov.template_fraction > 0.9
    z = target.vertices[ov.subject_vertices, 2]
    assert z.min() > -0.003 and z.max() < 0.021  # the upper half of the sphere; no blob, no lower half
    assert 0.4 < ov.subject_fraction * len(target.vertices) / len(sv) < 0.6
    cropped = ov.target(target)
    assert len(cropped.faces) == len(ov.subject_faces)
    flipped = TriangleSurface(target.vertices, target.faces[:, ::-1])
    assert find_overlap(v, upper, flipped, distance_mm=3.0).template_fraction == 0.0  # normals must agree


def test_partial_subject_with_extra_anatomy_and_reversed_winding(tmp_path, jaw_hyoid, jaw_hyoid_parts):
    """A cropped hyoid written with reversed winding plus a sphere the template lacks, in mm."""
    from converter.subject.manifest import load_subject
    from converter.subject.pipeline import BuildOptions, register_subject
    from converter.subject.synthetic import make_synthetic_subject

    syn = make_synthetic_subject(jaw_hyoid_parts, tmp_path, organs=("hyoid",), seed=6, amplitude=0.0015, rotation_deg=15.0,
                                 crop={"hyoid": 0.8}, extra={"hyoid": 0.006}, flip=("hyoid",))
    r = register_subject(load_subject(syn.toml), BuildOptions(template=jaw_hyoid, settings="fast"))
    assert r.flipped["hyoid"] >= 1
    row = r.registration["hyoid"]
    assert row["geometry"] == "partial" and row["d_mean_mm"] < 0.5 and row["d_mean_mm"] < row["aligned_d_mean_mm"]
    assert row["d_mean_all_mm"] > row["d_back_mean_mm"]  # the extra sphere stays far from the template: visible
    truth = syn.truth(jaw_hyoid_parts["hyoid"].nodes, r.alignment.subject_to_frame())
    keep = r.overlaps["hyoid"].template_vertices

    def rms(x):
        return np.sqrt(np.mean(np.sum((x[keep] - truth[keep]) ** 2, axis=1))) * 1e3

    # a partial surface leaves the template free to slide along it: nodes improve, to ~0.5 mm
    assert rms(r.positions["hyoid"]) < min(1.0, rms(r.start["hyoid"]))


def test_carried_surface_follows_registered_nodes():
    from converter.subject.parts import PartGeometry
    from converter.subject.pipeline import SETTINGS, _carry, _Context

    v, f = sphere_surface(0.01, (0.0, 0.0, 0.0), 2)
    skin_v, skin_f = sphere_surface(0.012, (0.0, 0.0, 0.0), 2)
    parts = {"bone": PartGeometry("bone", "rigid", v, triangles=f), "skin": PartGeometry("skin", "skin", skin_v, triangles=skin_f)}
    start = {n: p.nodes.copy() for n, p in parts.items()}
    ctx = _Context(parts, {}, {}, {}, start, SETTINGS["fast"], 0.01)
    shift = np.array([0.001, -0.002, 0.0005])
    moved = {"bone": v + shift}
    covered = skin_v[:2] + shift + 1e-4
    out = _carry(["skin"], ctx, moved, ["bone"], {"skin": (np.array([0, 1]), covered)})
    assert np.abs(out["skin"][2:] - (skin_v[2:] + shift)).max() < 1e-4
    assert np.array_equal(out["skin"][:2], covered)  # covered vertices take their registered positions


def test_rigid_mass_properties_stay_valid(jaw_hyoid):
    """An open (not watertight) bone mesh stretched non-uniformly keeps a physical inertia."""
    from converter.subject.parts import world_vertices
    from converter.subject.transfer import transfer_rigid, valid_inertia

    hyoid = jaw_hyoid.rigid["hyoid"]
    world = world_vertices(hyoid.pose, hyoid.mesh.vertices)
    c = world.mean(axis=0)
    out = transfer_rigid(hyoid, c + (world - c) * np.array([1.25, 0.9, 1.1]))
    assert valid_inertia(out.inertia)
    assert out.mass == pytest.approx(hyoid.mass * 1.25 * 0.9 * 1.1, rel=0.02)


def test_partial_without_overlap_is_a_clear_error(tmp_path, capsys, jaw_hyoid_parts):
    """A partial organ that lies nowhere near its template part (wrong frame) stops with one line."""
    from converter.cli import main
    from converter.subject.parts import compact

    v, f = compact(jaw_hyoid_parts["hyoid"].nodes, jaw_hyoid_parts["hyoid"].surface)
    lines = [f"v {a} {b} {c}" for a, b, c in v + [0.0, 0.0, 0.2]] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    (tmp_path / "hyoid.obj").write_text("\n".join(lines) + "\n")
    eye = "[[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]"
    (tmp_path / "subject.toml").write_text('[subject]\ntemplate = "jaw_hyoid"\n[organs.hyoid]\nsurface = "hyoid.obj"\n'
                                           f'geometry = "partial"\n[alignment]\nmatrix = {eye}\n')
    out = tmp_path / "out"
    rc = main(["build-subject", str(tmp_path / "subject.toml"), "--out", str(out), "--settings", "fast"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "no overlap" in err and "\n" not in err
    assert not out.exists()
