"""Template -> ``mujoco.MjSpec``: rigid bodies, TMJ, hyoid spring, flex soft tissue, tendon muscles.

The writer loads ``mjcf_templates/base.xml`` (options, defaults, visual, lights, cameras) and
extends it with :class:`mujoco.MjSpec` calls; no XML text is assembled by hand. Its helpers:
:mod:`~converter.mjcf.options` (options, the ``model.json`` index, names), :mod:`~converter.mjcf.joints`
(TMJ, hyoid, jointed parts), :mod:`~converter.mjcf.soft` (flexes and their node bodies, in the dof
order of :mod:`~converter.mjcf.dof_order`), :mod:`~converter.mjcf.muscles`, :mod:`~converter.mjcf.contacts`.

How each part of the template is realised (SI units, Badin frame):

* **Fixed bones** (cranium, maxilla): mesh geoms on the world body.
* **Jaw**: body frame = OBJ frame placed at the rest pose. Symmetric TMJ: slide joints along world
  x and z for the bicondylar midpoint, then a hinge about the condylar (y) axis through it; a joint
  equality couples the slides so the condyles follow the cubic guide z = f(s), s = -dx (the guide
  profile is exactly cubic, polycoef = (0, -a1, a2, -a3, 0)). The posterior wall is the slide-x limit
  (dx <= 0); the lateral walls act on lateral motion, which the symmetric joint does not have; the
  bite planes are small spheres on the jaw at ``lbite``/``rbite`` colliding with plane geoms placed
  through the planes' IP origins (shifted by the sphere radius), so the teeth cannot close past IP.
* **Jointed parts** (the larynx's cartilages, :class:`~converter.template.model.PartJoint`): a body
  that is a child of its parent part's body (or of the world), with a hinge (axis, range), a planar
  joint (two slides in the plane and a hinge about its normal) or six free DOFs (three slides and a
  ball at the part's joint origin) relative to the parent; the part's body damping as joint damping.
* **Ligaments**: tension-only spring tendons between two sites, ``springlength = [eps, L]`` with L
  the rest length (``eps`` = :data:`~converter.mjcf.muscles.SPRING_DEADBAND_LOW`, never 0: MuJoCo
  4.1 reads ``"0 L"`` as a cable), so zero force below L and -k (l - L) above; damping on the tendon.
* **Hyoid**: three world-axis slide joints with the frame spring's translational stiffness and a
  ball joint with its rotational stiffness (MuJoCo's ball spring is the axis-angle spring of
  ArtiSynth's RotAxisFrameMaterial), all at rest at the template's rest pose; body damping as joint
  damping.
* **Soft parts**: an explicit 3D flex over a conforming, all-positive tet split of the elements
  (:mod:`converter.mjcf.tetsplit`); each free node is a world-child body with three slide joints and
  a lumped mass (a node body with damped slides carrying a jointless vertex body, which realises
  mass-proportional Rayleigh damping inside the model); nodes attached to a bone are flex vertices in that bone's frame (exact, no
  constraint rows); fixed nodes are vertices on the world body.
* **Contacts**: frictionless tongue-maxilla and tongue-jaw contact against small convex slabs that
  follow the bone surfaces facing the tongue (:mod:`converter.mjcf.contacts`; a mesh geom would
  collide as its convex hull, which fills the mouth). Other soft parts have no contact yet.
* **Muscles**: every fibre segment is a two-site spatial tendon with an actuator
  (:mod:`converter.mjcf.muscles`): Peck law for jaw muscles, constant force for tongue fibres.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from converter.errors import InputError
from converter.mjcf import contacts as mj_contacts
from converter.mjcf import muscles as mj_muscles
from converter.mjcf.joints import (  # noqa: F401  (re-exported)
    BITE_SPHERE_RADIUS,
    SpringBushing,
    add_hyoid_joints,
    add_jaw_joints,
    add_part_joint,
    quat_from_matrix,
    spring_bushing,
)
from converter.mjcf.options import (  # noqa: F401  (re-exported: the writer's public names)
    MAX_TIMESTEP,
    MIN_TIMESTEP,
    NEWTON_ITERATIONS,
    NODE_BODY,
    VERTEX_BODY,
    VERTEX_SITE,
    ModelIndex,
    WriterOptions,
    check_timestep,
)
from converter.mjcf.soft import add_flex, add_node_bodies, flex_tets, node_body_order, plan_soft_part  # noqa: F401
from converter.template.model import (
    BodyPoint,
    EmbeddedPoint,
    NodePoint,
    PartJoint,
    RigidPart,
    Template,
    WorldPoint,
)

BASE_SCENE = Path(__file__).resolve().parents[2] / "mjcf_templates" / "base.xml"
ARENA_BASE, ARENA_BODIES, ARENA_PER_BODY = 512 << 20, 5000, 48 << 10  # bytes, bodies, bytes per extra body

def _add_mesh(spec: mujoco.MjSpec, name: str, part: RigidPart) -> str:
    mesh = spec.add_mesh(name=name)
    mesh.file = f"{name}.obj"
    return name


def _rigid_body(spec: mujoco.MjSpec, part: RigidPart, index: ModelIndex, parent: mujoco.MjsBody | None = None,
                parent_pose: np.ndarray | None = None) -> mujoco.MjsBody:
    """The body of a rigid part (the world body for a fixed one), a child of ``parent`` (default: the world)
    whose pose ``parent_pose`` (4x4 world, rest) places it."""
    if part.fixed:
        body = spec.worldbody
        geom_name = part.name
    else:
        rel = part.pose if parent_pose is None else np.linalg.inv(parent_pose) @ part.pose
        body = (parent or spec.worldbody).add_body(name=part.name, pos=rel[:3, 3].tolist(), quat=quat_from_matrix(rel[:3, :3]))
        body.explicitinertial = True
        body.mass = part.mass
        body.ipos = part.com.tolist()
        I = part.inertia
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        geom_name = f"{part.name}_mesh"
    g = body.add_geom(name=geom_name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=_add_mesh(spec, part.name, part))
    g.classname = spec.find_default("bone")
    if part.fixed:
        g.pos = part.pose[:3, 3].tolist()
        g.quat = quat_from_matrix(part.pose[:3, :3])
    index.bodies[part.name] = "world" if part.fixed else part.name
    return body


def _add_rigid_bodies(spec: mujoco.MjSpec, template: Template, index: ModelIndex) -> dict[str, mujoco.MjsBody]:
    """Every rigid part's body, jointed parts under their parents (parents first)."""
    joints = {j.part: j for j in template.joints.values()}
    bodies: dict[str, mujoco.MjsBody] = {}
    pending = list(template.rigid.values())
    while pending:
        ready = [p for p in pending if p.name not in joints or joints[p.name].parent in ("world", *bodies)]
        if not ready:
            raise InputError(f"joints of {[p.name for p in pending]}: parent part missing or cyclic")
        for part in ready:
            joint = joints.get(part.name)
            parent = None if joint is None or joint.parent == "world" else joint.parent
            if parent is not None and template.rigid[parent].fixed:
                parent = None
            bodies[part.name] = _rigid_body(spec, part, index, bodies.get(parent) if parent else None,
                                            template.rigid[parent].pose if parent else None)
            if joint is not None and not part.fixed:
                add_part_joint(bodies[part.name], part, joint, template, index)
        pending = [p for p in pending if p.name not in bodies]
    return bodies


def _add_ligaments(spec: mujoco.MjSpec, template: Template, owners: dict, cache: dict, index: ModelIndex) -> None:
    """Each ligament whose ends are in the model as a tension-only spring tendon (see the module docstring)."""
    present = {*template.rigid, *owners}
    eps = mj_muscles.SPRING_DEADBAND_LOW
    in_joints = {n: j.name for j in template.joints.values() for n in j.springs}
    for name, lig in template.ligaments.items():
        if name in in_joints:
            index.ligaments[name] = f"joint {in_joints[name]} (linearised stiffness)"
            continue
        if not {a.part for a in lig.ends if not isinstance(a, WorldPoint)} <= present:
            continue
        sites = [_site_for(spec, a, template, owners, cache) for a in lig.ends]
        tendon = mj_muscles.add_tendon(spec, name, sites, rgba=(0.95, 0.95, 0.9, 1.0))
        tendon.stiffness = [float(lig.stiffness), 0.0, 0.0]
        tendon.springlength = [eps, max(float(lig.rest_length), eps)]
        if lig.damping > 0:
            tendon.damping = [float(lig.damping), 0.0, 0.0]
        index.ligaments[name] = name


def _site_for(spec: mujoco.MjSpec, anchor, template: Template, owners: dict, cache: dict) -> str:
    """A site at an anchor (created once per anchor)."""
    if isinstance(anchor, NodePoint):
        key = ("node", anchor.part, anchor.node)
        if key in cache:
            return cache[key]
        body, local = owners[anchor.part].get(anchor.node, (None, None))
        if body is None:  # a node outside the flex (e.g. a styloid point): where the template fixes it
            body, local = "world", template.soft[anchor.part].nodes[anchor.node]
        if body.startswith(f"{anchor.part}_v"):
            name = VERTEX_SITE.format(part=anchor.part, node=anchor.node)
        else:
            name = f"{anchor.part}_n{anchor.node}_on_{body}"
            parent = spec.worldbody if body == "world" else spec.body(body)
            parent.add_site(name=name, pos=np.asarray(local).tolist())
        cache[key] = name
        return name
    if isinstance(anchor, BodyPoint):
        key = ("body", anchor.part, tuple(np.round(anchor.local, 9)))
        if key in cache:
            return cache[key]
        part = template.rigid[anchor.part]
        name = f"{anchor.part}_p{len(cache)}"
        if part.fixed:
            pos = part.pose[:3, :3] @ anchor.local + part.pose[:3, 3]
            spec.worldbody.add_site(name=name, pos=pos.tolist())
        else:
            spec.body(anchor.part).add_site(name=name, pos=np.asarray(anchor.local).tolist())
        cache[key] = name
        return name
    if isinstance(anchor, WorldPoint):
        key = ("world", tuple(np.round(anchor.position, 9)))
        if key not in cache:
            cache[key] = f"world_p{len(cache)}"
            spec.worldbody.add_site(name=cache[key], pos=np.asarray(anchor.position).tolist())
        return cache[key]
    if isinstance(anchor, EmbeddedPoint):
        key = ("embedded", anchor.part, tuple(np.round(anchor.rest, 9)))
        if key not in cache:
            k = anchor.dominant_node
            offset = np.asarray(anchor.rest) - template.soft[anchor.part].nodes[k]
            cache[key] = _offset_site(spec, template, owners, anchor.part, k, offset, f"{anchor.part}_e{len(cache)}")
        return cache[key]
    raise TypeError(f"unknown anchor {anchor!r}")


def _offset_site(spec: mujoco.MjSpec, template: Template, owners: dict, part: str, node: int,
                 offset: np.ndarray, name: str) -> str:
    """A site at ``node``'s rest position + ``offset`` (world), carried by the body that owns the node.

    Embedded points are approximated by their dominant node: vertex bodies only translate, so the
    site keeps its rest offset from that node (exact for rigid owners, first order for soft ones).
    """
    body, local = owners[part][node]
    if body == "world":
        pos = np.asarray(local) + offset
        spec.worldbody.add_site(name=name, pos=pos.tolist())
    elif body in template.rigid:
        R = template.rigid[body].pose[:3, :3]
        spec.body(body).add_site(name=name, pos=(np.asarray(local) + R.T @ offset).tolist())
    else:
        spec.body(body).add_site(name=name, pos=(np.asarray(local) + offset).tolist())
    return name


def _add_embedded_attachments(spec: mujoco.MjSpec, template: Template, owners: dict, index: ModelIndex) -> None:
    """FE-FE attachments as stiff ``connect`` equalities from each attached node's vertex body to the
    body that carries the target point's dominant node."""
    for att in template.attachments.values():
        if att.kind != "embedded" or att.part not in owners or att.target not in owners or not att.embedding:
            continue
        n_eq = 0
        for node, emb in zip(att.nodes, att.embedding):
            body1, _ = owners[att.part][int(node)]
            k = emb.dominant_node
            body2, _ = owners[att.target][k]
            if body1 == body2 or not body1.startswith(f"{att.part}_v"):
                continue
            eq = spec.add_equality(name=f"{att.name}_{int(node)}", type=mujoco.mjtEq.mjEQ_CONNECT,
                                   objtype=mujoco.mjtObj.mjOBJ_BODY, name1=body1,
                                   name2="world" if body2 == "world" else body2)
            eq.data[:3] = [0.0, 0.0, 0.0]
            eq.solref = [0.005, 1.0]
            n_eq += 1
        index.notes.append(f"attachment {att.name}: {n_eq} connect equalities to {att.target}")


def _add_muscles(spec: mujoco.MjSpec, template: Template, owners: dict, opts: WriterOptions,
                 index: ModelIndex, cache: dict | None = None) -> None:
    cache = {} if cache is None else cache
    present = {*template.rigid, *owners}
    for name, m in template.muscles.items():
        if not m.enabled and not opts.include_disabled_muscles:
            continue
        parts = {a.part for f in m.fascicles for a in f if not isinstance(a, WorldPoint)}
        if not parts <= present:
            continue
        actuators, tendons = [], []
        if m.law is not None:
            sites = [_site_for(spec, a, template, owners, cache) for a in m.fascicles[0]]
            h = mj_muscles.add_peck_muscle(spec, name, sites, m.fmax, m.law)
            actuators.append(h.actuator)
            tendons.append(h.tendon)
        else:
            k = 0
            for f, fmax in zip(m.fascicles, m.segment_fmax):
                for j in range(len(f) - 1):
                    s0 = _site_for(spec, f[j], template, owners, cache)
                    s1 = _site_for(spec, f[j + 1], template, owners, cache)
                    h = mj_muscles.add_constant_force_fibre(spec, f"{name}/{k:03d}", [s0, s1], float(fmax[j]))
                    actuators.append(h.actuator)
                    tendons.append(h.tendon)
                    k += 1
        index.muscles[name] = {"structure": m.structure, "side": m.side, "actuators": actuators,
                               "tendons": tendons, "fmax": m.fmax,
                               "law": "peck" if m.law is not None else "constant"}


def resolve_exciters(template: Template, index: ModelIndex) -> None:
    """Each exciter group -> {actuator name: gain}, through nested groups and muscles."""

    def expand(target: str, gain: float, seen: tuple[str, ...]) -> dict[str, float]:
        if target in index.muscles:
            return {a: gain for a in index.muscles[target]["actuators"]}
        group = template.exciters.get(target)
        if group is None or target in seen:
            return {}
        out: dict[str, float] = {}
        for t, g in zip(group.targets, group.gains):
            for a, v in expand(t, gain * g, seen + (target,)).items():
                out[a] = out.get(a, 0.0) + v
        return out

    for name in template.exciters:
        acts = expand(name, 1.0, ())
        if acts:
            index.exciters[name] = acts


def _add_skins(spec: mujoco.MjSpec, template: Template, owners: dict, index: ModelIndex) -> None:
    """Each template skin as a MuJoCo ``<skin>``: linear blend over bone bodies.

    Rigid masters contribute their body; a soft master contributes the bodies that carry the nodes
    of each vertex's nearest-point embedding (vertex bodies, or the bone a node is attached to),
    weighted by the master weight (thesis eq. 2.7) times the embedding's shape-function weights.
    Masters not present in the model (a soft part left out) are dropped and the weights renormalised.
    """
    for skin in template.skins.values():
        per_bone: dict[str, dict[int, float]] = {}
        for j, master in enumerate(skin.masters):
            w = skin.weights[:, j]
            if master in template.rigid:
                bone = "world" if template.rigid[master].fixed else master
                acc = per_bone.setdefault(bone, {})
                for v in np.nonzero(w > 1e-6)[0]:
                    acc[int(v)] = acc.get(int(v), 0.0) + float(w[v])
            elif master in owners:
                for v, emb in enumerate(skin.embeddings[master]):
                    if w[v] <= 1e-6:
                        continue
                    for node, nw in zip(emb.nodes, emb.weights):
                        bone = owners[master][int(node)][0]
                        acc = per_bone.setdefault(bone, {})
                        acc[v] = acc.get(v, 0.0) + float(w[v] * nw)
        total = np.zeros(len(skin.mesh.vertices))
        for acc in per_bone.values():
            for v, x in acc.items():
                total[v] += x
        model_skin = spec.add_skin(name=skin.name)
        model_skin.vert = np.asarray(skin.mesh.vertices, float).ravel().tolist()
        model_skin.face = np.asarray(skin.mesh.faces, int).ravel().tolist()
        model_skin.rgba = [0.55, 0.75, 0.95, 0.35]
        model_skin.inflate = 0.0
        names, bindpos, bindquat, vertid, vertweight = [], [], [], [], []
        for bone, acc in per_bone.items():
            pose = _rest_pose(template, owners, bone)
            names.append(bone)
            bindpos.extend(pose[:3, 3].tolist())
            bindquat.extend(quat_from_matrix(pose[:3, :3]))
            ids = sorted(acc)
            vertid.append(ids)
            vertweight.append([acc[v] / total[v] for v in ids])
        model_skin.bodyname = names
        model_skin.bindpos = bindpos
        model_skin.bindquat = bindquat
        model_skin.vertid = vertid
        model_skin.vertweight = vertweight
        index.notes.append(f"skin {skin.name}: {len(skin.mesh.vertices)} vertices on {len(names)} bones "
                           f"(masters {', '.join(m for m in skin.masters if m in template.rigid or m in owners)})")


def _rest_pose(template: Template, owners: dict, body: str) -> np.ndarray:
    """World pose (4x4) of a model body at the rest state."""
    if body == "world":
        return np.eye(4)
    if body in template.rigid:
        return template.rigid[body].pose
    for part, own in owners.items():
        prefix = f"{part}_v"
        if body.startswith(prefix):
            T = np.eye(4)
            T[:3, 3] = template.soft[part].nodes[int(body[len(prefix):])]
            return T
    raise KeyError(body)


def build_spec(template: Template, opts: WriterOptions | None = None) -> tuple[mujoco.MjSpec, ModelIndex]:
    """Build the MjSpec of a template. Mesh assets are referenced as ``<part>.obj`` files."""
    opts = opts or WriterOptions()
    spec = mujoco.MjSpec.from_file(str(BASE_SCENE))
    spec.compiler.degree = False
    spec.modelname = f"frankmj_{template.name}"
    spec.option.timestep = opts.timestep
    spec.option.gravity = np.asarray(template.gravity, float).tolist()
    index = ModelIndex()
    bodies = _add_rigid_bodies(spec, template, index)
    if "jaw" in bodies and template.jaw_joint is not None:
        add_jaw_joints(spec, bodies["jaw"], template, index)
    if "hyoid" in bodies:
        add_hyoid_joints(bodies["hyoid"], template, index)
    soft = opts.soft_parts if opts.soft_parts is not None else tuple(template.soft)
    for name in soft:
        if name not in template.soft:
            raise InputError(f"soft part '{name}' is not in template '{template.name}'")
    plans = {name: plan_soft_part(template, template.soft[name], index) for name in soft}
    node_order = node_body_order(template, plans, opts, index)
    add_node_bodies(spec, {n: p.part for n, p in plans.items()}, node_order,
                     {n: p.nodes for n, p in plans.items()}, {n: p.masses for n, p in plans.items()})
    owners = {name: add_flex(spec, plan, opts, index) for name, plan in plans.items()}
    if opts.contacts and "tongue" in owners:
        mj_contacts.add_tongue_contacts(spec, template, index.notes)
    _add_embedded_attachments(spec, template, owners, index)
    sites: dict = {}
    _add_muscles(spec, template, owners, opts, index, sites)
    _add_ligaments(spec, template, owners, sites, index)
    _add_skins(spec, template, owners, index)
    resolve_exciters(template, index)
    for set_name, ms in template.markers.items():
        if set_name == "muscle_points":
            continue
        for mname, anchor in ms.markers.items():
            if isinstance(anchor, BodyPoint) and anchor.part in template.rigid:
                part = template.rigid[anchor.part]
                site = f"marker_{mname}"
                parent = spec.worldbody if part.fixed else spec.body(anchor.part)
                pos = anchor.local if not part.fixed else part.pose[:3, :3] @ anchor.local + part.pose[:3, 3]
                parent.add_site(name=site, pos=np.asarray(pos).tolist(), rgba=[1, 0.8, 0, 1], group=2)
                index.markers[mname] = site
    if opts.iterations is not None:
        spec.option.iterations = opts.iterations
    elif index.tmj:
        spec.option.iterations = NEWTON_ITERATIONS
        index.notes.append(f"solver iterations capped at {NEWTON_ITERATIONS}: the TMJ guide equality makes every "
                           "step a Newton solve, and the cap stops MuJoCo's qacc_smooth CG (which only seeds "
                           "Newton) from running 100 unconverged iterations per step")
    # counted, not len(spec.bodies), which takes MuJoCo 4.1 ~18 s on the full template (quadratic)
    n_bodies = 1 + sum(not p.fixed for p in template.rigid.values()) + 2 * len(node_order)
    if n_bodies > ARENA_BODIES:
        # The collision broadphase's scratch space grows with the number of bodies: the full face
        # (~33k bodies) needs ~0.8 GB beyond the base arena.
        spec.memory = max(int(spec.memory), ARENA_BASE + ARENA_PER_BODY * (n_bodies - ARENA_BODIES))
    index.notes += template.notes
    return spec, index
