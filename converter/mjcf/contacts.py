"""Tongue-bone contact: the oral surfaces of the maxilla and jaw as many small convex mesh geoms.

ArtiSynth collides the tongue's surface with the (non-convex) maxilla and jaw meshes, frictionless.
MuJoCo collides a mesh geom as its convex hull, which for either bone fills the oral cavity. This
module therefore cuts the part of each bone surface that the tongue can reach into small,
near-planar **patches** and adds each patch as its own convex mesh geom (its vertices plus the same
vertices pushed ``thickness`` back into the bone, so the hull is a thin slab that follows the
surface) on the bone's body: the world body for the maxilla, ``jaw`` for the jaw.

Which faces become patches (all distances at the template's rest posture, metres):

* within ``reach`` of the tongue's rest surface, and facing it (the face normal points towards the
  closest tongue surface point: the oral side; the maxilla mesh is open, its normals point into
  the mouth, as do the jaw's outward normals on its lingual side);
* not within ``clearance`` of the tongue's rest surface (a patch must not start in contact: the
  flex's vertex radius inflates the tongue), and for a bone that carries tongue nodes, not within
  ``attach_exclusion`` of those nodes (they move with that bone and must not collide with it).

Faces are grouped by a voxel grid of edge ``patch_size`` and, inside a voxel, by normal direction
(no two faces of a patch differ by more than ``max_normal_angle``), so the hull of a patch departs
from the surface only by the patch's sagitta (about size^2 / (8 R), a few tenths of a millimetre).

Contact is frictionless (``condim=1``); the patches use contact bit :data:`CONTACT_TONGUE` in
``conaffinity`` only and the tongue flex uses it in ``contype`` only, so patches collide with the
tongue and nothing else (not with each other, the bite stops or the bones). The patches render in
a hidden group (3) so images are unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from converter.geometry import closest_point_on_triangles
from converter.mjcf.tetsplit import split_to_tets
from converter.template.model import Template

CONTACT_TONGUE = 8  # contype/conaffinity bit: tongue flex <-> bone patches (the bite stops use 4 and 16)
PATCH_GROUP = 3  # hidden render group (as the bite stops)
PATCH_RGBA = (0.2, 0.5, 0.9, 0.4)


@dataclass(frozen=True)
class ContactOptions:
    """How the bone contact patches are built and how stiff the contact is (SI units).

    reach: bone faces farther than this from the tongue's rest surface get no patch (m).
    patch_size: voxel edge that groups faces into patches (m).
    max_normal_angle: largest angle between two face normals of one patch (rad).
    thickness: how far each patch's slab extends behind the surface, into the bone (m).
    clearance: faces closer than this to the tongue's rest surface get no patch (m); must exceed
        the flex vertex radius plus ``margin``.
    attach_exclusion: faces closer than this to tongue nodes attached to the same bone get no
        patch (m).
    margin: contact margin of the patch geoms (m): contacts are generated this far before touching.
    solref, solimp: MuJoCo contact softness of the patches (time constant s, damping ratio; impedance).
    max_hull_vertices: MuJoCo ``maxhullvert`` of each patch mesh (-1: exact hull).
    passive: MuJoCo's experimental flex ``passive`` contact (an implicit penalty force instead of
        constraint rows) for the static (maxilla) patches; off by default.
    bones: which rigid parts get patches.
    """

    reach: float = 0.018
    patch_size: float = 0.004
    max_normal_angle: float = np.deg2rad(50.0)
    thickness: float = 0.002
    clearance: float = 0.001
    attach_exclusion: float = 0.004
    margin: float = 0.0
    solref: tuple[float, float] = (0.01, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.0005, 0.5, 2.0)
    max_hull_vertices: int = -1
    passive: bool = False
    bones: tuple[str, ...] = ("maxilla", "jaw")


@dataclass
class ContactReport:
    """What :func:`add_tongue_contacts` added.

    n_geoms: patch geoms per bone. n_faces: bone faces covered per bone. excluded: faces left out
    per bone for being too close to the tongue or to its attached nodes. settings: the contact
    parameters used. notes: one line per bone, also appended to the model index notes.
    """

    part: str
    n_geoms: dict[str, int] = field(default_factory=dict)
    n_faces: dict[str, int] = field(default_factory=dict)
    excluded: dict[str, int] = field(default_factory=dict)
    geoms: dict[str, list[str]] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass
class Patch:
    """One convex patch: ``faces`` (indices into the bone mesh) and its hull points (body-local, m)."""

    faces: np.ndarray
    points: np.ndarray
    normal: np.ndarray


def soft_surface(template: Template, part: str) -> tuple[np.ndarray, np.ndarray]:
    """Boundary triangles of a soft part's tet split at rest: (nodes (N,3) world m, faces (F,3))."""
    soft = template.soft[part]
    split = split_to_tets(soft.nodes, soft.cells)
    nodes = split.all_nodes(soft.nodes)
    tets = split.tets
    tri = np.concatenate([tets[:, [1, 2, 3]], tets[:, [0, 3, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 1]]])
    key = np.sort(tri, axis=1)
    _, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return nodes, tri[count[inv.ravel()] == 1]


def _face_geometry(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroids (F,3), unit normals (F,3) and areas (F,) of triangles."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(n, axis=1)
    return (a + b + c) / 3.0, n / np.maximum(2.0 * area, 1e-300)[:, None], area


def closest_points_near(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                        cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest points of ``points`` (P,3) on a triangle mesh, for points within ``cutoff`` (m).

    Only triangles whose bounding sphere lies within ``cutoff`` of a point are tested (a KD-tree on
    the triangle centroids), so the cost follows the number of near pairs. Returns (closest (P,3),
    distance (P,) with ``inf`` beyond ``cutoff``, face index (P,) with -1 beyond ``cutoff``).
    """
    points = np.asarray(points, float).reshape(-1, 3)
    tri = np.asarray(vertices, float)[np.asarray(faces)]
    cen = tri.mean(axis=1)
    rad = float(np.linalg.norm(tri - cen[:, None], axis=2).max()) if len(tri) else 0.0
    dist = np.full(len(points), np.inf)
    best = np.zeros_like(points)
    face = np.full(len(points), -1)
    if not len(tri) or not len(points):
        return best, dist, face
    lists = cKDTree(cen).query_ball_point(points, cutoff + rad)
    counts = np.fromiter((len(x) for x in lists), int, len(lists))
    if counts.sum() == 0:
        return best, dist, face
    pi = np.repeat(np.arange(len(points)), counts)
    fi = np.fromiter((f for x in lists for f in x), int, int(counts.sum()))
    q = closest_point_on_triangles(points[pi], tri[fi, 0], tri[fi, 1], tri[fi, 2])
    d = np.linalg.norm(q - points[pi], axis=1)
    order = np.lexsort((d, pi))  # by point, nearest first
    first = order[np.r_[True, pi[order][1:] != pi[order][:-1]]]
    hit = d[first] <= cutoff
    rows = pi[first][hit]
    dist[rows], best[rows], face[rows] = d[first][hit], q[first][hit], fi[first][hit]
    return best, dist, face


def _sample_surface(nodes: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle on a barycentric grid finer than ``spacing`` (m), vertices included."""
    out = [nodes[np.unique(faces)]]
    for a, b, c in nodes[faces]:
        n = max(1, int(np.ceil(max(np.linalg.norm(b - a), np.linalg.norm(c - b), np.linalg.norm(a - c)) / spacing)))
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        m = (i + j) <= n
        u, v = i[m] / n, j[m] / n
        out.append(a + u[:, None] * (b - a) + v[:, None] * (c - a))
    return np.concatenate(out)


def distance_to_surface(points: np.ndarray, nodes: np.ndarray, faces: np.ndarray,
                        cutoff: float, exact_below: float, spacing: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) and closest point of ``points`` to a triangle surface.

    Exact below ``exact_below``; elsewhere approximated by the nearest of points sampled on the
    surface every ``spacing`` (error below ``spacing``). Points farther than ``cutoff`` get ``inf``.
    """
    samples = _sample_surface(nodes, faces, spacing)
    dist, k = cKDTree(samples).query(points, distance_upper_bound=cutoff + spacing)
    closest = np.where(np.isfinite(dist)[:, None], samples[np.minimum(k, len(samples) - 1)], points)
    near = dist < exact_below + spacing
    if near.any():
        q, d, _ = closest_points_near(points[near], nodes, faces, exact_below + spacing)
        ok = np.isfinite(d)
        idx = np.flatnonzero(near)[ok]
        dist[idx], closest[idx] = d[ok], q[ok]
    dist[dist > cutoff] = np.inf
    return dist, closest


def select_faces(V_world: np.ndarray, F: np.ndarray, tongue: tuple[np.ndarray, np.ndarray],
                 attached: np.ndarray, opts: ContactOptions) -> tuple[np.ndarray, int]:
    """Indices of bone faces that get patches, and how many reachable faces were excluded.

    ``V_world``: bone vertices at rest (m); ``tongue``: (nodes, faces) of the tongue rest surface;
    ``attached``: (K,3) rest positions of tongue nodes attached to this bone.
    """
    cen, nrm, area = _face_geometry(V_world, F)
    dist, closest = distance_to_surface(cen, *tongue, cutoff=opts.reach, exact_below=opts.clearance)
    reachable = np.isfinite(dist) & (area > 0)
    facing = ((closest - cen) * nrm).sum(axis=1) > 0.0
    cand = reachable & facing
    # a face whose nearest corner is inside the clearance also starts too close
    _, vd, _ = closest_points_near(V_world, *tongue, cutoff=opts.clearance)
    too_close = (np.isfinite(vd[F])).any(axis=1) | (dist < opts.clearance)
    if len(attached):
        da, _ = cKDTree(attached).query(cen)
        too_close |= da < opts.attach_exclusion
    keep = cand & ~too_close
    return np.flatnonzero(keep), int((cand & too_close).sum())


def build_patches(V: np.ndarray, F: np.ndarray, faces: np.ndarray, opts: ContactOptions) -> list[Patch]:
    """Group ``faces`` of mesh (V body-local m, F) into near-planar patches with slab hull points."""
    cen, nrm, area = _face_geometry(V, F)
    cell = np.floor(cen[faces] / opts.patch_size).astype(np.int64)
    _, cell_id = np.unique(cell, axis=0, return_inverse=True)
    cos_max = np.cos(opts.max_normal_angle / 2.0)  # about a seed normal: pairs differ by <= max angle
    patches: list[Patch] = []
    for c in range(int(cell_id.max()) + 1 if len(faces) else 0):
        left = faces[cell_id.ravel() == c]
        while len(left):
            seed = left[np.argmax(area[left])]
            member = nrm[left] @ nrm[seed] >= cos_max
            group = left[member]
            left = left[~member]
            n = (nrm[group] * area[group, None]).sum(axis=0)
            n /= np.linalg.norm(n)
            pts = V[np.unique(F[group])]
            patches.append(Patch(group, np.concatenate([pts, pts - opts.thickness * n]), n))
    return patches


def _attached_nodes(template: Template, part: str, bone: str) -> np.ndarray:
    """Rest positions (K,3, world m) of the nodes of ``part`` rigidly attached to ``bone``."""
    idx = [int(n) for a in template.attachments.values()
           if a.part == part and a.kind == "rigid" and a.target == bone for n in a.nodes]
    return template.soft[part].nodes[idx] if idx else np.zeros((0, 3))


def configure_flex(flex: mujoco.MjsFlex, opts: ContactOptions) -> None:
    """Contact settings of the soft flex: collides (frictionless) with the patches only, not itself."""
    flex.contype = CONTACT_TONGUE
    flex.conaffinity = 0
    flex.condim = 1
    flex.selfcollide = mujoco.mjtFlexSelf.mjFLEXSELF_NONE
    flex.margin = opts.margin
    flex.solref = list(opts.solref)
    flex.solimp = list(opts.solimp)
    flex.passive = opts.passive


def add_patch_geoms(spec: mujoco.MjSpec, body: mujoco.MjsBody, prefix: str, patches: list[Patch],
                    opts: ContactOptions, pose: np.ndarray | None = None) -> list[str]:
    """One point-cloud mesh asset and one mesh geom ``<prefix><k>`` per patch on ``body``.

    Patch points are in ``body``'s frame, or mapped by the 4x4 ``pose`` first (used for bones on
    the world body, whose mesh frame is the bone's pose). MuJoCo collides each as its convex hull.
    """
    names = []
    for k, p in enumerate(patches):
        pts = p.points if pose is None else p.points @ pose[:3, :3].T + pose[:3, 3]
        name = f"{prefix}{k}"
        # names are set after creation: add_* with a name checks it against every element
        mesh = spec.add_mesh(uservert=pts.ravel().tolist())
        mesh.name = name
        mesh.maxhullvert = opts.max_hull_vertices
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, contype=0,
                          conaffinity=CONTACT_TONGUE, condim=1, group=PATCH_GROUP, margin=opts.margin,
                          solref=list(opts.solref), solimp=list(opts.solimp), rgba=list(PATCH_RGBA),
                          mass=0.0)
        g.name = name
        names.append(name)
    return names


def add_tongue_contacts(spec: mujoco.MjSpec, template: Template, index_notes: list[str], *,
                        part: str = "tongue", opts: ContactOptions | None = None) -> ContactReport:
    """Add frictionless contact between the flex ``part`` and the oral surfaces of the bones.

    Call after the soft parts are added (the flex named ``part`` must exist, else nothing is
    added). Sets the flex's contact settings (:func:`configure_flex`) and adds one mesh asset and
    geom per patch, named ``<bone>_contact<k>``, on the world body (fixed bones) or the bone's body.
    Bones absent from the template are skipped. Appends one line per bone to ``index_notes``.
    """
    opts = opts or ContactOptions()
    report = ContactReport(part=part, settings={
        "contact_bit": CONTACT_TONGUE, "condim": 1, "margin_m": opts.margin, "solref": list(opts.solref),
        "solimp": list(opts.solimp), "reach_m": opts.reach, "patch_size_m": opts.patch_size,
        "thickness_m": opts.thickness, "clearance_m": opts.clearance,
        "attach_exclusion_m": opts.attach_exclusion, "passive": opts.passive, "group": PATCH_GROUP})
    flex = next((f for f in spec.flexes if f.name == part), None)
    if flex is None or part not in template.soft:
        report.notes.append(f"contacts: no flex '{part}', no tongue contact added")
        index_notes += report.notes
        return report
    configure_flex(flex, opts)
    tongue = soft_surface(template, part)
    for bone in opts.bones:
        if bone not in template.rigid:
            continue
        rigid = template.rigid[bone]
        pose = np.asarray(rigid.pose, float)
        V = np.asarray(rigid.mesh.vertices, float)
        F = np.asarray(rigid.mesh.faces)
        faces, n_excl = select_faces(V @ pose[:3, :3].T + pose[:3, 3], F, tongue,
                                     _attached_nodes(template, part, bone), opts)
        patches = build_patches(V, F, faces, opts)
        if rigid.fixed:
            names = add_patch_geoms(spec, spec.worldbody, f"{bone}_contact", patches, opts, pose)
        else:
            names = add_patch_geoms(spec, spec.body(bone), f"{bone}_contact", patches, opts)
        report.geoms[bone] = names
        report.n_geoms[bone] = len(patches)
        report.n_faces[bone] = int(len(faces))
        report.excluded[bone] = n_excl
        report.notes.append(
            f"contacts: {part}-{bone}: {len(patches)} convex patch geoms over {len(faces)} oral-side faces within "
            f"{opts.reach * 1e3:.0f} mm of the rest {part} ({n_excl} faces within {opts.clearance * 1e3:.1f} mm of it "
            f"or {opts.attach_exclusion * 1e3:.0f} mm of its nodes attached to the {bone} left out); frictionless")
    index_notes += report.notes
    return report
