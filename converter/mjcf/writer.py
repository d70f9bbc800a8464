"""Template -> ``mujoco.MjSpec``: rigid bodies, TMJ, hyoid spring, flex soft tissue, tendon muscles.

The writer loads ``mjcf_templates/base.xml`` (options, defaults, visual, lights, cameras) and
extends it with :class:`mujoco.MjSpec` calls; no XML text is assembled by hand.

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

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from converter.errors import InputError
from converter.mjcf import contacts as mj_contacts
from converter.mjcf import dof_order
from converter.mjcf import material as mj_material
from converter.mjcf import muscles as mj_muscles
from converter.mjcf.tetsplit import TetSplit, split_to_tets
from converter.registration.elements import degenerate
from converter.template.model import (
    BodyPoint,
    EmbeddedPoint,
    NodePoint,
    PartJoint,
    RigidPart,
    SoftPart,
    Template,
    WorldPoint,
)

BASE_SCENE = Path(__file__).resolve().parents[2] / "mjcf_templates" / "base.xml"

BITE_SPHERE_RADIUS = 0.001  # m
JAW_HINGE_RANGE = (-0.6, 0.25)  # rad about +y from the rest pose (positive closes); bite planes stop closing
JAW_TRAVEL_RANGE = (-0.012, 0.0)  # m of world-x condyle travel: forward up to the end of the guide
VERTEX_SITE = "{part}_n{node}"
VERTEX_BODY = "{part}_v{node}"
NODE_BODY = "{part}_s{node}"
CONTACT_STOP = (4, 16)  # contype/conaffinity bits of the two bite stops (one per side: a plane must not
# stop the other side's point, which lies 0.6-0.7 mm below it at rest; bit 8 is the tongue's)
_AXES = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
ARENA_BASE, ARENA_BODIES, ARENA_PER_BODY = 512 << 20, 5000, 48 << 10  # bytes, bodies, bytes per extra body
# Solver iteration cap when an always-active equality row (the TMJ guide) is present, so that every
# step is a Newton solve (1-3 iterations in every scenario; the same end postures to 1e-4 mm for caps
# 4-100). In MuJoCo 4.0.1 the cap also bounded the block-preconditioned CG that seeded Newton with
# qacc_smooth, which at the default 100 ran 100 unconverged iterations every step (~22 % of it); 4.1
# solves qacc_smooth by a direct Cholesky under Newton (changelog 4.1.0 item 13), so the cap now only
# stops a Newton solve that would not converge (counted by `frankmj simulate`).
NEWTON_ITERATIONS = 10


@dataclass
class WriterOptions:
    """Choices of the MJCF writer.

    ``soft_parts``: which soft parts to include (None = all in the template). ``elastic3d``: 1 for
    MuJoCo's Stable Neo-Hookean material (robust at large strain; not writable to XML, see
    :mod:`converter.mjcf.export`), 0 for Saint Venant-Kirchhoff. ``contacts``: frictionless
    tongue-maxilla/jaw contact through convex bone patches (:mod:`converter.mjcf.contacts`).
    ``iterations``: MuJoCo's solver iteration cap; None = :data:`NEWTON_ITERATIONS` when the model has
    the TMJ guide equality (so every step is a Newton solve), MuJoCo's default otherwise.
    ``dof_order``, ``dof_direction``: how the node bodies are ordered (:mod:`converter.mjcf.dof_order`;
    ``"file"`` keeps node-file order, as frankmj did before MuJoCo 4.1).
    """

    timestep: float = 0.005
    soft_parts: tuple[str, ...] | None = None
    elastic3d: int = 1
    vertex_radius: float = 0.0005
    include_disabled_muscles: bool = False
    contacts: bool = True
    iterations: int | None = None
    dof_order: str = "amd"
    dof_direction: str = "reversed"

    def __post_init__(self) -> None:
        self.timestep = check_timestep(self.timestep)
        if self.dof_order not in dof_order.ORDER_METHODS:
            raise InputError(f"dof order {self.dof_order!r}: choose from {', '.join(dof_order.ORDER_METHODS)}")
        if self.dof_direction not in dof_order.DIRECTIONS:
            raise InputError(f"dof direction {self.dof_direction!r}: choose from {', '.join(dof_order.DIRECTIONS)}")


MAX_TIMESTEP = 0.05  # s: beyond this the discrete step's damping swamps the dynamics (0.75 mm at 20 ms)
MIN_TIMESTEP = 1e-4  # s: 50x finer than the exported 5 ms; below it a run takes hours per simulated second


def check_timestep(dt: float, what: str = "timestep") -> float:
    """``dt`` in seconds if it is a usable MuJoCo step for these models, else :class:`InputError`.

    From :data:`MIN_TIMESTEP` to :data:`MAX_TIMESTEP`; values above 1 s are taken for milliseconds by
    mistake and named so.
    """
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number of seconds, got {dt!r}") from None
    if not np.isfinite(dt) or dt <= 0:
        raise InputError(f"{what} must be a positive number of seconds, got {dt}")
    if dt > MAX_TIMESTEP:
        hint = f" (is {dt:g} in milliseconds? frankmj uses seconds: {dt / 1000:g} s)" if dt >= 1 else ""
        raise InputError(f"{what} {dt:g} s is larger than {MAX_TIMESTEP} s{hint}")
    if dt < MIN_TIMESTEP:
        raise InputError(f"{what} {dt:g} s is smaller than {MIN_TIMESTEP:g} s (a run would take hours per simulated "
                         "second; models are written with 0.005 s)")
    return dt


@dataclass
class ModelIndex:
    """What the writer created, by template name (serialised to ``model.json``)."""

    bodies: dict[str, str] = field(default_factory=dict)
    flexes: dict[str, dict] = field(default_factory=dict)
    muscles: dict[str, dict] = field(default_factory=dict)
    exciters: dict[str, dict[str, float]] = field(default_factory=dict)
    markers: dict[str, str] = field(default_factory=dict)
    joints: dict[str, list[str]] = field(default_factory=dict)
    ligaments: dict[str, str] = field(default_factory=dict)
    tmj: dict = field(default_factory=dict)
    mass_damping: dict[str, float] = field(default_factory=dict)
    dof_order: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _quat(R: np.ndarray) -> list[float]:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return [float(w), float(x), float(y), float(z)]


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
        body = (parent or spec.worldbody).add_body(name=part.name, pos=rel[:3, 3].tolist(), quat=_quat(rel[:3, :3]))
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
        g.quat = _quat(part.pose[:3, :3])
    index.bodies[part.name] = "world" if part.fixed else part.name
    return body


def _add_jaw_joints(spec: mujoco.MjSpec, jaw: mujoco.MjsBody, template: Template, index: ModelIndex) -> None:
    part = template.rigid["jaw"]
    joint = template.jaw_joint
    R = part.pose[:3, :3]
    condyles = np.array([g.point for g in joint.guides])
    centre = condyles.mean(axis=0)
    names = ["jaw_protrusion", "jaw_depression", "jaw_hinge"]
    jaw.add_joint(name=names[0], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(R.T @ [1.0, 0, 0]).tolist(),
                  pos=centre.tolist(), range=list(JAW_TRAVEL_RANGE), damping=part.damping[0])
    jaw.add_joint(name=names[1], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(R.T @ [0, 0, 1.0]).tolist(),
                  pos=centre.tolist(), damping=part.damping[0])
    jaw.add_joint(name=names[2], type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 1.0, 0.0], pos=centre.tolist(),
                  range=list(JAW_HINGE_RANGE), damping=part.damping[1])
    a1, a2, a3 = joint.guides[0].coefficients
    eq = spec.add_equality(name="tmj_guide", type=mujoco.mjtEq.mjEQ_JOINT, name1=names[1], name2=names[0])
    eq.data[:5] = [0.0, -a1, a2, -a3, 0.0]
    eq.solref = [0.005, 1.0]
    bites = [p for p in joint.planes if p.enabled and "BITE" in p.name]
    if len(bites) > len(CONTACT_STOP):
        raise InputError(f"jaw joint: {len(bites)} bite planes, the writer supports {len(CONTACT_STOP)}")
    for plane, bit in zip(bites, CONTACT_STOP):
        jaw.add_geom(name=f"{plane.name.lower()}_point", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                     size=[BITE_SPHERE_RADIUS, 0, 0], pos=plane.point.tolist(),
                     contype=bit, conaffinity=0, mass=0, group=3, rgba=[0.2, 0.8, 0.2, 0.3])
        n = plane.normal / np.linalg.norm(plane.normal)
        z = n
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        spec.worldbody.add_geom(name=f"{plane.name.lower()}_plane", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                size=[0.01, 0.01, 0.001], pos=(plane.origin - BITE_SPHERE_RADIUS * n).tolist(),
                                quat=_quat(np.column_stack([x, y, z])), contype=0, conaffinity=bit,
                                group=3, rgba=[0.2, 0.8, 0.2, 0.3])
    index.joints["jaw"] = names
    index.tmj = {
        "guides": [{"name": g.name, "point_local": g.point.tolist(), "origin": g.origin.tolist(),
                    "coefficients": list(g.coefficients), "s_max": g.s_max} for g in joint.guides],
        "realisation": "symmetric: slides x,z + hinge y at the bicondylar midpoint; joint equality z = f(-x)",
        "equality": "tmj_guide",
    }


def _add_hyoid_joints(hyoid: mujoco.MjsBody, template: Template, index: ModelIndex) -> None:
    part = template.rigid["hyoid"]
    spring = template.springs.get("hyoid_maxilla")
    k = spring.stiffness if spring else 0.0
    kr = spring.rot_stiffness if spring else 0.0
    R = part.pose[:3, :3]
    names = []
    for ax, label in zip(np.eye(3), "xyz"):
        names.append(f"hyoid_{label}")
        hyoid.add_joint(name=names[-1], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(R.T @ ax).tolist(),
                        stiffness=k, damping=part.damping[0])
    names.append("hyoid_rotation")
    hyoid.add_joint(name=names[-1], type=mujoco.mjtJoint.mjJNT_BALL, pos=part.com.tolist(),
                    stiffness=kr, damping=part.damping[1])
    index.joints["hyoid"] = names


def _in_plane_axes(normal: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """The two world axes (label, unit vector) of the plane normal to ``normal`` (which must be a world axis)."""
    axes = [(label, ax) for label, ax in zip("xyz", np.eye(3)) if abs(float(np.dot(ax, normal))) < 1e-9]
    if len(axes) != 2:
        raise InputError(f"planar joint normal {np.round(normal, 6).tolist()} is not a world axis")
    return axes


@dataclass(frozen=True)
class SpringBushing:
    """The exact linearisation at rest of zero-rest-length springs between a part and its parent.

    Springs of stiffness k_i (N/m) and damping d_i (N s/m) between coincident points p_i give, for a
    small translation u and rotation theta about the stiffness-weighted centroid ``centre`` c, the
    energy 1/2 sum k_i |u + theta x (p_i - c)|^2 = 1/2 K |u|^2 + 1/2 theta^T K_r theta (no coupling, by
    the choice of c), K = sum k_i, K_r = sum k_i (|r_i|^2 I - r_i r_i^T), r_i = p_i - c. ``axes``
    (3x3, columns, world at rest) are the principal axes of K_r and ``k_rotation`` its eigenvalues
    (N m/rad); the damping likewise (N s/m; N m s/rad on the same axes).
    """

    centre: np.ndarray
    k_linear: float
    d_linear: float
    axes: np.ndarray
    k_rotation: np.ndarray
    d_rotation: np.ndarray


def spring_bushing(template: Template, joint: PartJoint) -> SpringBushing:
    """The :class:`SpringBushing` of the ligaments ``joint.springs`` (zero rest length, ends on the
    joint's part and parent at coincident rest points, within 0.1 mm)."""
    pts, k, d = [], [], []
    for name in joint.springs:
        lig = template.ligaments[name]
        ends = [template.rigid[a.part].pose[:3, :3] @ a.local + template.rigid[a.part].pose[:3, 3] for a in lig.ends]
        if lig.rest_length > 1e-4 or np.linalg.norm(ends[0] - ends[1]) > 1e-4:
            raise InputError(f"joint {joint.name}: ligament {name} is not a zero-length spring")
        pts.append(0.5 * (ends[0] + ends[1]))
        k.append(lig.stiffness)
        d.append(lig.damping)
    P, kk, dd = np.asarray(pts), np.asarray(k), np.asarray(d)
    c = (kk[:, None] * P).sum(axis=0) / kk.sum()
    r = P - c

    def rotational(w: np.ndarray) -> np.ndarray:
        return sum(wi * (ri @ ri * np.eye(3) - np.outer(ri, ri)) for wi, ri in zip(w, r))

    lam, axes = np.linalg.eigh(rotational(kk))
    d_rot = np.einsum("ji,jk,ki->i", axes, rotational(dd), axes)
    return SpringBushing(c, float(kk.sum()), float(dd.sum()), axes, lam, d_rot)


def _add_part_joint(body: mujoco.MjsBody, part: RigidPart, joint: PartJoint, template: Template,
                    index: ModelIndex) -> None:
    """A part's :class:`PartJoint` as MuJoCo joints of its body (frames and axes at the rest pose).

    A free joint held by zero-length springs (``joint.springs``) becomes three slides and three
    hinges about the principal axes of its :func:`spring_bushing`, with that stiffness and damping:
    as tendons, zero-rest-length springs have no direction at rest, and the 0.6 g arytenoids rang
    at the step frequency (period 2 dt, 1.5 mrad) instead of settling."""
    R, inv = part.pose[:3, :3], np.linalg.inv(part.pose)
    origin = (inv[:3, :3] @ joint.origin + inv[:3, 3]).tolist()
    lin, rot = joint.damping
    names: list[str] = []

    def slide(label: str, axis: np.ndarray, stiffness: float = 0.0, damping: float = 0.0) -> None:
        names.append(f"{joint.name}_{label}")
        body.add_joint(name=names[-1], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(R.T @ axis).tolist(),
                       stiffness=stiffness, damping=lin + damping)

    if joint.kind == "hinge":
        names.append(joint.name)
        j = body.add_joint(name=joint.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=(R.T @ joint.axis).tolist(),
                           pos=origin, damping=rot)
        if joint.range is not None:
            j.range = list(joint.range)
    elif joint.kind == "planar":
        for label, axis in _in_plane_axes(np.asarray(joint.axis, float)):
            slide(label, axis)
        names.append(f"{joint.name}_rotation")
        body.add_joint(name=names[-1], type=mujoco.mjtJoint.mjJNT_HINGE, axis=(R.T @ joint.axis).tolist(),
                       pos=origin, damping=rot)
    elif joint.kind == "free" and joint.springs:
        bushing = spring_bushing(template, joint)
        for label, axis in zip("xyz", np.eye(3)):
            slide(label, axis, bushing.k_linear, bushing.d_linear)
        centre = (inv[:3, :3] @ bushing.centre + inv[:3, 3]).tolist()
        for i, (axis, k, c) in enumerate(zip(bushing.axes.T, bushing.k_rotation, bushing.d_rotation)):
            names.append(f"{joint.name}_r{i}")
            body.add_joint(name=names[-1], type=mujoco.mjtJoint.mjJNT_HINGE, axis=(R.T @ axis).tolist(), pos=centre,
                           stiffness=float(k), damping=rot + float(c))
    elif joint.kind == "free":
        for label, axis in zip("xyz", np.eye(3)):
            slide(label, axis)
        names.append(f"{joint.name}_rotation")
        body.add_joint(name=names[-1], type=mujoco.mjtJoint.mjJNT_BALL, pos=origin, damping=rot)
    else:
        raise InputError(f"joint {joint.name}: unknown kind {joint.kind!r}")
    index.joints[part.name] = names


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
                _add_part_joint(bodies[part.name], part, joint, template, index)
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


def _lumped_masses(nodes: np.ndarray, tets: np.ndarray, density: float) -> np.ndarray:
    a, b, c, d = (nodes[tets[:, i]] for i in range(4))
    vol = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0
    m = np.zeros(len(nodes))
    np.add.at(m, tets.ravel(), np.repeat(density * vol / 4.0, 4))
    return m


def _add_node_bodies(spec: mujoco.MjSpec, parts: dict[str, SoftPart], order: Sequence[tuple[str, int]],
                     nodes: dict[str, np.ndarray], masses: dict[str, np.ndarray]) -> None:
    """Add a node body per free node, in ``order`` (the dof order, :mod:`converter.mjcf.dof_order`).

    A node body carries the lumped mass and three world-axis slides whose damping realises
    mass-proportional Rayleigh damping (alpha m); the flex vertex is its jointless child body (with
    the node's site), because MuJoCo refuses joint damping on a flex vertex body itself. (MjSpec
    appends are O(1) from MuJoCo 4.1, changelog item 26: the face's ~35k node elements are added
    directly.)
    """
    for part_name, n in order:
        alpha = parts[part_name].material.rayleigh_alpha
        mass = max(float(masses[part_name][n]), 1e-7)
        body = spec.worldbody.add_body(pos=nodes[part_name][n].tolist(), explicitinertial=True, mass=mass,
                                       ipos=[0.0, 0.0, 0.0], inertia=[mass * 1e-6] * 3)
        body.name = NODE_BODY.format(part=part_name, node=n)
        for ax, label in zip(_AXES, "xyz"):
            joint = body.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE, axis=ax, damping=alpha * mass)
            joint.name = f"{body.name}_{label}"
        vertex = body.add_body()
        vertex.name = VERTEX_BODY.format(part=part_name, node=n)
        vertex.add_site().name = VERTEX_SITE.format(part=part_name, node=n)


def flex_tets(name: str, split: TetSplit) -> tuple[np.ndarray, str | None]:
    """The tets of ``split`` a flex can start from, and a note naming those dropped (or None).

    A flex must not start inverted or flat: a flat tet gets a stiffness ~1/volume (1e41 N/m for the
    FRANK soft palate's flat source tet, mean ratio 5e-9), which freezes its vertices and ruins the
    conditioning of every step. Dropped: non-positive tets (the rare element with no positive split,
    one distorted face wedge), tets with mean ratio <= 1e-9, and degenerate ones by the project's
    one rule (:func:`converter.registration.elements.degenerate`, 1e-6 of the median volume).

    Raises:
        InputError: the dropped tets hold more than 0.01 % of the part's volume.
    """
    bad = (split.tet_volume <= 0) | (split.tet_eta <= 1e-9) | degenerate(split.tet_volume)
    if not bad.any():
        return split.tets, None
    lost = float(np.abs(split.tet_volume[bad]).sum() / np.abs(split.tet_volume).sum())
    if lost > 1e-4:
        raise InputError(f"soft part '{name}': {int(bad.sum())} tets of the simulation split are "
                         f"inverted or flat ({lost:.2%} of the volume)")
    return split.tets[~bad], (f"{name}: dropped {int(bad.sum())} inverted or flat tets of degenerate or "
                              f"distorted source elements ({lost:.1e} of the volume)")


@dataclass
class _SoftPlan:
    """A soft part's simulation mesh before it enters the spec: tets, nodes, lumped masses, and the
    body that owns each node (bones and the world for attached and fixed nodes)."""

    part: SoftPart
    split: TetSplit
    tets: np.ndarray
    nodes: np.ndarray
    masses: np.ndarray
    owner: dict[int, tuple[str, np.ndarray]]
    verts: np.ndarray
    free: list[int]


def _plan_soft_part(template: Template, part: SoftPart, index: ModelIndex) -> _SoftPlan:
    """Split a soft part into tets and find which nodes are attached (see :func:`flex_tets`)."""
    split = split_to_tets(part.nodes, part.cells)
    tets, note = flex_tets(part.name, split)
    if note:
        index.notes.append(note)
    nodes = split.all_nodes(part.nodes)  # Steiner points, if any, follow the input nodes
    masses = _lumped_masses(nodes, tets, part.material.density)
    owner: dict[int, tuple[str, np.ndarray]] = {}
    for att in template.attachments.values():
        if att.part != part.name:
            continue
        if att.kind == "rigid":
            body = template.rigid[att.target]
            name = "world" if body.fixed else att.target
            local = att.local if not body.fixed else (body.pose[:3, :3] @ att.local.T).T + body.pose[:3, 3]
            for n, p in zip(att.nodes, local):
                owner[int(n)] = (name, np.asarray(p))
        elif att.kind == "fixed":
            for n in att.nodes:
                owner[int(n)] = ("world", part.nodes[int(n)].copy())
    verts = np.unique(tets)
    free = [int(n) for n in verts if int(n) not in owner]
    return _SoftPlan(part, split, tets, nodes, masses, owner, verts, free)


def _node_body_order(template: Template, plans: dict[str, _SoftPlan], opts: WriterOptions,
                     index: ModelIndex) -> list[tuple[str, int]]:
    """The free nodes of every soft part in dof order (:mod:`converter.mjcf.dof_order`)."""
    keys = [(name, n) for name, plan in plans.items() for n in plan.free]
    gid = {key: i for i, key in enumerate(keys)}
    groups: list[np.ndarray] = []
    for name, plan in plans.items():
        lookup = np.full(len(plan.nodes), -1, np.int64)
        for n in plan.free:
            lookup[n] = gid[(name, n)]
        groups.extend(dof_order.element_groups(plan.tets, lookup))
    for att in template.attachments.values():  # the FE-FE connect equalities
        if att.kind == "embedded" and att.part in plans and att.target in plans and att.embedding:
            for node, emb in zip(att.nodes, att.embedding):
                k = int(emb.nodes[int(np.argmax(emb.weights))])
                groups.append(np.array([gid.get((att.part, int(node)), -1), gid.get((att.target, k), -1)]))
    for m in template.muscles.values():  # tendon segments between two node bodies
        for f in m.fascicles:
            ends = [gid.get((a.part, a.node), -1) if isinstance(a, NodePoint) else -1 for a in f]
            groups.extend(np.array(pair) for pair in zip(ends[:-1], ends[1:]))
    order = dof_order.vertex_order(dof_order.coupling_graph(len(keys), groups), opts.dof_order,
                                   opts.dof_direction)
    index.dof_order = order.summary()
    return [keys[i] for i in order.body_order]


def _add_flex(spec: mujoco.MjSpec, plan: _SoftPlan, opts: WriterOptions,
              index: ModelIndex) -> dict[int, tuple[str, np.ndarray]]:
    """Add one planned soft part as a flex; returns node -> (body name, body-local position) for every node."""
    part, owner, verts, tets = plan.part, dict(plan.owner), plan.verts, plan.tets
    vmap = {int(n): i for i, n in enumerate(verts)}
    for n in plan.free:
        owner[n] = (VERTEX_BODY.format(part=part.name, node=n), np.zeros(3))
    vertbody = [owner[int(n)][0] for n in verts]
    vert = np.concatenate([owner[int(n)][1] for n in verts]).tolist()
    el = mj_material.flex_elasticity(_constitutive(part), elastic3d=opts.elastic3d)
    flex = spec.add_flex(name=part.name, dim=3, radius=opts.vertex_radius, vertbody=vertbody, vert=vert,
                         elem=np.vectorize(vmap.get)(tets).ravel().tolist(), young=el.young,
                         poisson=el.poisson, damping=el.damping, contype=0, conaffinity=0)
    flex.rgba = [0.85, 0.45, 0.45, 1.0]
    flex.elastic3d = opts.elastic3d
    index.flexes[part.name] = {
        "flex": part.name,
        "n_tets": len(tets),
        "vertex_nodes": verts.tolist(),
        "vertex_bodies": vertbody,
        "node_sites": {str(n): VERTEX_SITE.format(part=part.name, node=n) for n in verts if owner[int(n)][0].startswith(part.name + "_v")},
        "young": el.young, "poisson": el.poisson, "damping": el.damping,
        "elastic3d": opts.elastic3d,
        "split": plan.split.summary() if hasattr(plan.split, "summary") else {},
    }
    if part.material.rayleigh_alpha:
        index.mass_damping[part.name] = part.material.rayleigh_alpha  # realised as node-body slide damping
    return owner


def _constitutive(part: SoftPart) -> mj_material.Material:
    """The template material of a soft part as the material module's constitutive law."""
    m = part.material
    if m.kind == "linear":
        return mj_material.LinearElastic(part.name, young=m.young, poisson=m.poisson, density=m.density,
                                         alpha=m.rayleigh_alpha, beta=m.rayleigh_beta)
    return mj_material.MooneyRivlin(part.name, c10=m.c10, c20=m.c20, c01=m.c01, bulk=m.bulk_modulus,
                                    incompressible=m.incompressible, density=m.density,
                                    alpha=m.rayleigh_alpha, beta=m.rayleigh_beta)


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
            k = int(anchor.nodes[int(np.argmax(anchor.weights))])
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
            k = int(emb.nodes[int(np.argmax(emb.weights))])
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
            bindquat.extend(_quat(pose[:3, :3]))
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
        _add_jaw_joints(spec, bodies["jaw"], template, index)
    if "hyoid" in bodies:
        _add_hyoid_joints(bodies["hyoid"], template, index)
    soft = opts.soft_parts if opts.soft_parts is not None else tuple(template.soft)
    for name in soft:
        if name not in template.soft:
            raise InputError(f"soft part '{name}' is not in template '{template.name}'")
    plans = {name: _plan_soft_part(template, template.soft[name], index) for name in soft}
    node_order = _node_body_order(template, plans, opts, index)
    _add_node_bodies(spec, {n: p.part for n, p in plans.items()}, node_order,
                     {n: p.nodes for n, p in plans.items()}, {n: p.masses for n, p in plans.items()})
    owners = {name: _add_flex(spec, plan, opts, index) for name, plan in plans.items()}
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
