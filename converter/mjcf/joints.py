"""The joints of the MJCF writer's rigid parts: the jaw's TMJ, the hyoid's spring, jointed parts.

* **Jaw** (:func:`add_jaw_joints`): symmetric TMJ: slide joints along world x and z for the
  bicondylar midpoint, then a hinge about the condylar (y) axis through it; a joint equality couples
  the slides so the condyles follow the cubic guide; the posterior wall is the slide-x limit; the
  bite planes are small spheres on the jaw colliding with plane geoms through the planes' origins.
* **Hyoid** (:func:`add_hyoid_joints`): three world-axis slides with the frame spring's stiffness and
  a ball joint with its rotational stiffness; body damping as joint damping.
* **Jointed parts** (:func:`add_part_joint`, the larynx's cartilages): a hinge, a planar joint or six
  free dofs relative to the parent part, springs linearised as a :class:`SpringBushing`.

See :mod:`converter.mjcf.writer` for how these fit in the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from converter.errors import InputError
from converter.mjcf.options import ModelIndex
from converter.template.model import PartJoint, RigidPart, Template

BITE_SPHERE_RADIUS = 0.001  # m
JAW_HINGE_RANGE = (-0.6, 0.25)  # rad about +y from the rest pose (positive closes); bite planes stop closing
JAW_TRAVEL_RANGE = (-0.012, 0.0)  # m of world-x condyle travel: forward up to the end of the guide
CONTACT_STOP = (4, 16)  # contype/conaffinity bits of the two bite stops (one per side: a plane must not
# stop the other side's point, which lies 0.6-0.7 mm below it at rest; bit 8 is the tongue's)
def quat_from_matrix(R: np.ndarray) -> list[float]:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return [float(w), float(x), float(y), float(z)]


def add_jaw_joints(spec: mujoco.MjSpec, jaw: mujoco.MjsBody, template: Template, index: ModelIndex) -> None:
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
                                quat=quat_from_matrix(np.column_stack([x, y, z])), contype=0, conaffinity=bit,
                                group=3, rgba=[0.2, 0.8, 0.2, 0.3])
    index.joints["jaw"] = names
    index.tmj = {
        "guides": [{"name": g.name, "point_local": g.point.tolist(), "origin": g.origin.tolist(),
                    "coefficients": list(g.coefficients), "s_max": g.s_max} for g in joint.guides],
        "realisation": "symmetric: slides x,z + hinge y at the bicondylar midpoint; joint equality z = f(-x)",
        "equality": "tmj_guide",
    }


def add_hyoid_joints(hyoid: mujoco.MjsBody, template: Template, index: ModelIndex) -> None:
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


def add_part_joint(body: mujoco.MjsBody, part: RigidPart, joint: PartJoint, template: Template,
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
