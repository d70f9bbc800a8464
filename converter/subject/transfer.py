"""Functionality transfer (thesis §3.2.5): a subject :class:`~converter.template.model.Template` from
the template and the registered node positions of its parts.

Body frames keep their template poses (the registration runs in the template frame at the
subject's size), so everything body-local is recomputed as ``inverse(pose) x new world position``:

* rigid parts: new mesh; mass scaled by the volume change (constant density); COM moved by the
  mesh centroid displacement; inertia changed by the mesh inertia change at the template's
  effective density (falls back to the new mesh's own inertia if that is not positive definite);
* muscle / marker / ligament anchors: a :class:`BodyPoint` by its barycentric coordinates and
  normal offset on the nearest triangle of its bone (surface-oriented FFD); a :class:`NodePoint`
  follows its node; an :class:`EmbeddedPoint` by its shape-function weights; a :class:`WorldPoint`
  by the deformation map (inverse-distance interpolation of the node displacements);
* Peck optimal and maximum lengths, and ligament rest lengths, scale with the rest-length change;
* attachments are kept: rigid ``local`` recomputed, embedded rest points re-evaluated;
* TMJ guides and planes: the best rigid fit of the jaw vertices around each joint point moves the
  point (and rotates plane normals); guide origins follow the point at the intercuspal pose;
* skins get their registered meshes; soft parts' other configurations move by the node displacement.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from converter.registration.proximity import TriangleMeshIndex
from converter.registration.rigid import fit_similarity
from converter.subject.parts import PartGeometry, local_vertices, world_vertices
from converter.template.model import (
    Anchor,
    BodyPoint,
    EmbeddedPoint,
    Muscle,
    NodePoint,
    RigidPart,
    SurfaceMesh,
    Template,
    WorldPoint,
)

FloatArray = np.ndarray

JOINT_RADIUS = 0.012
"""Radius (m) of the jaw-vertex neighbourhood whose rigid motion moves a joint point."""


@dataclass
class DeformationMap:
    """Smooth interpolation of node displacements: ``old`` (N, 3) -> ``new`` (N, 3), m."""

    old: FloatArray
    new: FloatArray
    k: int = 8

    def __post_init__(self) -> None:
        self._tree = cKDTree(self.old)

    def __call__(self, points: FloatArray) -> FloatArray:
        p = np.atleast_2d(np.asarray(points, float))
        d, idx = self._tree.query(p, k=min(self.k, len(self.old)))
        d = d.reshape(len(p), -1)
        idx = idx.reshape(len(p), -1)
        w = 1.0 / np.maximum(d, 1e-9) ** 2
        w /= w.sum(axis=1, keepdims=True)
        disp = np.einsum("pk,pki->pi", w, (self.new - self.old)[idx])
        return p + disp


@dataclass
class SurfaceMap:
    """Surface-oriented FFD of one triangle mesh (old -> new vertices, m): a point keeps its
    barycentric coordinates on the nearest triangle and its normal offset (scaled by the triangle's
    size change)."""

    old: FloatArray
    new: FloatArray
    faces: np.ndarray

    def __post_init__(self) -> None:
        self._index = TriangleMeshIndex(self.old, self.faces, k=8)

    @staticmethod
    def _frame(v: FloatArray, f: np.ndarray) -> tuple[FloatArray, FloatArray]:
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        area = np.linalg.norm(n, axis=1)
        return n / np.maximum(area, 1e-300)[:, None], area

    def __call__(self, points: FloatArray) -> FloatArray:
        p = np.atleast_2d(np.asarray(points, float))
        cp = self._index.query(p)
        f = self.faces[cp.face]
        n0, a0 = self._frame(self.old, f)
        n1, a1 = self._frame(self.new, f)
        offset = np.einsum("pi,pi->p", p - cp.point, n0)
        tangential = p - cp.point - offset[:, None] * n0  # ~0 unless the point projects on an edge
        scale = np.sqrt(np.maximum(a1, 1e-300) / np.maximum(a0, 1e-300))
        base = np.einsum("pk,pki->pi", cp.bary, self.new[f])
        return base + (offset * scale)[:, None] * n1 + tangential * scale[:, None]


@dataclass
class _Context:
    template: Template
    parts: dict[str, PartGeometry]
    new: dict[str, FloatArray]
    world_map: DeformationMap
    surface_maps: dict[str, SurfaceMap]


CLOSED_ENOUGH = 0.02
"""A mesh whose divergence-theorem volume is at least this fraction of its bounding box is treated
as closed for its mass properties (the template hyoid is nearly, not exactly, watertight)."""


def _mass_properties(vertices: FloatArray, faces: np.ndarray) -> tuple[float, FloatArray, FloatArray, bool]:
    """Volume (m^3), centroid (3,), inertia about the centroid and whether it is per unit volume.

    Closed (or nearly closed) meshes: the unit-density volume integrals (inertia in m^5). Open
    meshes: the vertex mean and the inertia of unit point masses divided by their number (inertia
    per unit mass, m^2); the volume is then only indicative."""
    import trimesh

    m = trimesh.Trimesh(vertices, faces, process=False)
    vol = float(m.volume)
    box = float(np.prod(np.ptp(np.asarray(vertices, float), axis=0)))
    if abs(vol) > 0 and (m.is_watertight or abs(vol) >= CLOSED_ENOUGH * box):
        sign = 1.0 if vol > 0 else -1.0
        return abs(vol), np.asarray(m.center_mass, float), sign * np.asarray(m.moment_inertia, float), True
    c = vertices.mean(axis=0)
    r = vertices - c
    inertia = (np.eye(3) * np.sum(r * r) - r.T @ r) / len(vertices)
    return float(abs(vol)), c, inertia, False


def valid_inertia(inertia: FloatArray, rtol: float = 1e-6) -> bool:
    """Positive principal moments that satisfy the triangle inequality (as MuJoCo requires)."""
    e = np.sort(np.linalg.eigvalsh(0.5 * (inertia + inertia.T)))
    return bool(e[0] > 0 and e[0] + e[1] >= e[2] * (1 + rtol))


def transfer_rigid(part: RigidPart, new_world: FloatArray) -> RigidPart:
    """The rigid part with its registered mesh (world ``new_world`` at rest, same pose) and mass
    properties updated at constant density (thesis §3.2.5): mass by the volume ratio, COM by the
    centroid displacement, inertia by the change of the mesh's inertia. If that change would give
    an invalid tensor, the template's inertia is scaled instead (mass ratio x length ratio^2)."""
    faces = np.asarray(part.mesh.faces, np.int64)
    new_local = local_vertices(part.pose, new_world)
    out = replace(part, mesh=SurfaceMesh(new_local, faces, source=f"registered from {part.mesh.source}"),
                  com=np.array(part.com, float), inertia=np.array(part.inertia, float))
    if part.mass <= 0:
        return out
    v0, c0, i0, per_volume = _mass_properties(np.asarray(part.mesh.vertices, float), faces)
    v1, c1, i1, _ = _mass_properties(new_local, faces)
    ratio = v1 / v0 if v0 > 0 else 1.0
    out.mass = float(part.mass * ratio)
    out.com = np.asarray(part.com, float) + (c1 - c0)
    if per_volume:
        rho = part.mass / v0
        inertia = np.asarray(part.inertia, float) + rho * (i1 - i0)
    else:
        inertia = np.asarray(part.inertia, float) + out.mass * i1 - part.mass * i0
    inertia = 0.5 * (inertia + inertia.T)
    if not valid_inertia(inertia):
        inertia = np.asarray(part.inertia, float) * ratio ** (5.0 / 3.0)
    out.inertia = inertia
    return out


def _anchor_world(template: Template, a: Anchor, nodes: dict[str, FloatArray] | None = None) -> FloatArray:
    """World rest position (m) of an anchor in ``template`` (soft nodes from ``nodes`` when given)."""
    if isinstance(a, BodyPoint):
        return world_vertices(template.rigid[a.part].pose, np.asarray(a.local)[None])[0]
    if isinstance(a, NodePoint):
        src = nodes[a.part] if nodes and a.part in nodes else template.soft[a.part].nodes
        return np.asarray(src[a.node], float)
    if isinstance(a, EmbeddedPoint):
        return np.asarray(a.rest, float)
    return np.asarray(a.position, float)


def _transfer_anchor(ctx: _Context, a: Anchor) -> Anchor:
    if isinstance(a, BodyPoint):
        part = ctx.template.rigid[a.part]
        w = world_vertices(part.pose, np.asarray(a.local)[None])
        w1 = ctx.surface_maps[a.part](w) if a.part in ctx.surface_maps else ctx.world_map(w)
        return BodyPoint(a.part, local_vertices(part.pose, w1)[0])
    if isinstance(a, NodePoint):
        return a
    if isinstance(a, EmbeddedPoint):
        nodes = ctx.new.get(a.part)
        if nodes is None:
            return a
        rest = np.asarray(a.weights, float) @ nodes[np.asarray(a.nodes)]
        return EmbeddedPoint(a.part, a.nodes, a.weights, rest)
    return WorldPoint(ctx.world_map(np.asarray(a.position, float)[None])[0])


def _fascicle_length(template: Template, fascicle: list[Anchor], nodes: dict[str, FloatArray] | None = None) -> float:
    pts = np.array([_anchor_world(template, a, nodes) for a in fascicle])
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _length_ratio(old_t: Template, new_t: Template, fascicles_old: list[list[Anchor]], fascicles_new: list[list[Anchor]]) -> float:
    l0 = np.array([_fascicle_length(old_t, f) for f in fascicles_old])
    l1 = np.array([_fascicle_length(new_t, f) for f in fascicles_new])
    ok = l0 > 1e-9
    return float(l1[ok].sum() / l0[ok].sum()) if ok.any() else 1.0


def _rigid_fit_near(old: FloatArray, new: FloatArray, point: FloatArray, radius: float = JOINT_RADIUS):
    """Best rigid fit (no scale) of the vertices within ``radius`` of ``point`` (at least 30)."""
    d = np.linalg.norm(old - point, axis=1)
    sel = d <= radius
    if sel.sum() < 30:
        sel = np.argsort(d)[:30]
    return fit_similarity(old[sel], new[sel], scale=False)


def _transfer_joint(ctx: _Context, new_t: Template) -> None:
    joint = new_t.jaw_joint
    if joint is None or "jaw" not in ctx.new:
        return
    jaw = ctx.template.rigid["jaw"]
    pose = np.asarray(jaw.pose, float)
    ip = np.asarray(joint.ip_pose, float)
    old = ctx.parts["jaw"].nodes
    new = ctx.new["jaw"]

    def move(local: FloatArray) -> tuple[FloatArray, FloatArray]:
        w = world_vertices(pose, np.asarray(local)[None])[0]
        fit = _rigid_fit_near(old, new, w)
        local1 = local_vertices(pose, fit.apply(w[None]))[0]
        # the fit's rotation, seen in the intercuspal world frame
        rot_ip = ip[:3, :3] @ pose[:3, :3].T @ fit.rotation @ pose[:3, :3] @ ip[:3, :3].T
        return local1, rot_ip

    guides = []
    for g in joint.guides:
        p1, _ = move(g.point)
        origin = np.asarray(g.origin, float) + ip[:3, :3] @ (p1 - np.asarray(g.point, float))
        guides.append(replace(g, point=p1, origin=origin))
    planes = []
    for pl in joint.planes:
        p1, rot = move(pl.point)
        origin = np.asarray(pl.origin, float) + ip[:3, :3] @ (p1 - np.asarray(pl.point, float))
        normal = rot @ np.asarray(pl.normal, float)
        planes.append(replace(pl, point=p1, origin=origin, normal=normal / np.linalg.norm(normal)))
    new_t.jaw_joint = replace(joint, guides=guides, planes=planes, source=joint.source + "; transferred to the subject")


def transfer_template(template: Template, parts: dict[str, PartGeometry], new: dict[str, FloatArray], name: str) -> Template:
    """The subject template: ``new[part]`` (N, 3) m are the registered world rest positions of every
    part in ``parts`` (nodes of soft parts, mesh vertices of rigid parts and skins)."""
    present = [n for n in parts if n in new]
    world_map = DeformationMap(np.concatenate([parts[n].nodes for n in present]), np.concatenate([new[n] for n in present]))
    smaps = {n: SurfaceMap(parts[n].nodes, new[n], parts[n].surface) for n in template.rigid if n in new}
    ctx = _Context(template, parts, new, world_map, smaps)
    out = copy.deepcopy(template)
    out.name = name
    for n, part in template.rigid.items():
        if n in new:
            out.rigid[n] = transfer_rigid(part, new[n])
    for n, soft in out.soft.items():
        if n in new:
            disp = new[n] - soft.nodes
            soft.configurations = {k: v + disp if v.shape == disp.shape else v for k, v in soft.configurations.items()}
            soft.nodes = np.array(new[n], float)
    for n, skin in out.skins.items():
        verts = new.get(n, world_map(skin.mesh.vertices))
        skin.mesh = SurfaceMesh(np.array(verts, float), skin.mesh.faces, source=f"registered from {skin.mesh.source}")
        skin.embeddings = {m: [_transfer_anchor(ctx, e) for e in embs] for m, embs in skin.embeddings.items()}  # type: ignore[misc]
    for mname, m in template.muscles.items():
        fas = [[_transfer_anchor(ctx, a) for a in f] for f in m.fascicles]
        out.muscles[mname] = replace(out.muscles[mname], fascicles=fas)
    for mname, m in template.muscles.items():
        nm: Muscle = out.muscles[mname]
        if m.law is not None:
            ratio = _length_ratio(template, out, m.fascicles, nm.fascicles)
            nm.law = replace(m.law, opt_length=m.law.opt_length * ratio, max_length=m.law.max_length * ratio)
    for lname, lig in template.ligaments.items():
        ends = tuple(_transfer_anchor(ctx, a) for a in lig.ends)
        ratio = _length_ratio(template, out, [list(lig.ends)], [list(ends)])
        out.ligaments[lname] = replace(out.ligaments[lname], ends=ends, rest_length=lig.rest_length * ratio)  # type: ignore[arg-type]
    for aname, att in out.attachments.items():
        if att.kind == "rigid" and att.target in out.rigid:
            pose = out.rigid[att.target].pose
            att.local = local_vertices(pose, out.soft[att.part].nodes[np.asarray(att.nodes)])
        elif att.kind == "embedded" and att.embedding:
            att.embedding = [_transfer_anchor(ctx, e) for e in att.embedding]  # type: ignore[misc]
    for ms in out.markers.values():
        ms.markers = {k: _transfer_anchor(ctx, a) for k, a in ms.markers.items()}
    _transfer_joint(ctx, out)
    out.notes.append(f"subject '{name}': registered from template '{template.name}' (Tang 2017 §3.2); "
                     "poses kept, meshes, anchors, joints, masses and muscle lengths transferred")
    return out
