"""The QL2 larynx (Moisik & Gick 2017) as rigid parts of the template: cartilages, joints, muscles, ligaments.

Sources (fetched at run time, never shipped), in ``larynx_QL2/data/larynx_QL2/``: the cartilage
meshes ``thyroid``, ``cricoid``, ``arytenoid_L/R``, ``cuneiform_L/R``, ``epiglottis`` (``.obj``,
metres, QL2's y-up frame) and ``tissues.csv`` (point-to-point muscles, ligaments and joints; read
by :func:`converter.io.ql2.read_ql2_tissues`). How QL2 uses them was read from ArtiSynth's
``larynx_QL2/components/{Structures,HardBody,Tissue,Contractile,Ligamentous,Diarthrotic}.java``.

Frame. QL2 stores the Badin mandible and maxilla meshes unchanged, so its frame maps exactly onto
the Badin frame (library notes §5.2, residual 8e-7 m): x_B = z + 0.1322376, y_B = x,
z_B = y + 0.0248916 (m), a proper rotation (a cyclic axis permutation) plus a translation
(:data:`QL2_TO_BADIN`). Every point and mesh here is mapped by it; the parts' body frames are the
mapped mesh frames, at the identity pose (the template's rest posture is QL2's loaded posture).

Parts. Mass properties from the mapped meshes at QL2's uniform cartilage density 1900 kg/m^3
(``HardBody``), by the divergence theorem as ArtiSynth computes them (the thyroid mesh is open, 13
pieces). Body damping as ``HardBody``: 0.1 N s/m and 1e-5 N m s/rad. QL2's hyoid is not used: its
tissues attach to the template's hyoid at the same world points (see :func:`hyoid_point`). QL2's
hyoid is another mesh than the template's (x[0.104, 0.137] vs x[0.110, 0.139] m), so those points lie
2-7 mm off the template hyoid's surface (lateral thyrohyoid ligament 2.1 mm, thyrohyoid muscles
6.7-7.0 mm, omohyoid 7.3 mm); moving them onto it needs a fit of the two hyoids (an unconstrained
rigid ICP of the two meshes leaves 1.6-2.9 mm RMS and shifts sideways, so it is not used).

Joints (:class:`~converter.template.model.PartJoint`):

* thyroid and epiglottis: planar in the mid-sagittal plane (QL2's ``FULL_PLANAR_JOINT_X``: x_B, z_B
  slides and a hinge about y_B);
* cricothyroid: a hinge of the cricoid on the thyroid about the axis through the two
  cricothyroid joints of ``tissues.csv`` (the line through the left joint's two points, which is
  also the right one's), range [-60, 60] degrees as in the file. QL2 makes it a compliant revolute
  joint (linear compliance 1e-3 m/N, rotary 0.1 rad/(N m)) and disables the right one; here it is
  one rigid hinge;
* cricoarytenoid: ``tissues.csv`` defines no joint; it holds each arytenoid on the cricoid by five
  zero-rest-length springs (the cricoarytenoid ligaments, 50 N/m each, between coincident points), so
  each arytenoid is free (6 DOF) relative to the cricoid and those springs are its joint, as in QL2;
* cuneiforms: fixed, as QL2's ``Structures`` creates them (non-dynamic); what moves them in QL2's
  demo is the laryngeal mucosa FEM, which is not part of this slice.

Muscles: every ``tissues.csv`` muscle between larynx parts, the hyoid and QL2's fixed ``anchor``
(the sternum, scapula and styloid ends) is a Peck muscle with QL2's own law (``Contractile``):
optimal length = the length at load l0, maximum length 1.2 l0, the file's passive fraction and
tendon ratio; ArtiSynth's ``PeckAxialMuscle`` multiplies both the force and the damping by the
file's force scaling s, and QL2 also sets the maximum force to s, so Fmax = s^2 (N) and the damping
is s d (N s/m). The omohyoid's middle point is a via point fixed in space (QL2: a particle tied to
the anchor by a stiff spring). Names are thesis Table A.6's abbreviations (A.5 for the
stylopharyngeus; TEG, OH are not in the tables) with ``_L``/``_R``.

Ligaments: every ``tissues.csv`` ligament between larynx parts, the hyoid and the anchor, as a
tension-only spring with the file's stiffness and damping; rest length 0 where the file says so,
else the length at load (QL2's ``Ligamentous``; QL2's are linear springs that also push). Names
are Table A.7's abbreviations.

Not built here (and why): the laryngeal mucosa FEM ``larynx_fem.csv`` and its FEM muscles (next
slice of issue 16); the pharyngeal constrictors and pharynx ligaments (their ends are QL2's
pharynx particles: the pharynx slice); QL2's jaw/hyoid muscles and TMJ ligaments/planes, stylohyoid,
digastrics, geniohyoid (the template has its own, thesis Table A.1) and the hyoid stabilisers (the
template's hyoid-maxilla frame spring plays that role).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from converter.data import fetch
from converter.io.ql2 import QL2Tissue, read_ql2_tissues
from converter.io.surface import read_surface
from converter.template.jaw_hyoid import apply, mass_properties
from converter.template.model import (
    Anchor,
    BodyPoint,
    ExciterGroup,
    Ligament,
    Muscle,
    PartJoint,
    PeckLaw,
    Provenance,
    RigidPart,
    Side,
    Template,
    WorldPoint,
)

DATA = "larynx_QL2/data/larynx_QL2/"
TISSUES = DATA + "tissues.csv"
CARTILAGES = ("thyroid", "cricoid", "arytenoid_L", "arytenoid_R", "epiglottis", "cuneiform_L", "cuneiform_R")
"""QL2 cartilages in build order (every joint parent before its child)."""
FIXED_CARTILAGES = ("cuneiform_L", "cuneiform_R")

QL2_TO_BADIN = np.array([
    [0.0, 0.0, 1.0, 0.1322376],
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0248916],
    [0.0, 0.0, 0.0, 1.0],
])
"""Exact rigid map QL2 frame -> Badin frame (m), library notes §5.2."""

CARTILAGE_DENSITY = 1900.0  # kg/m^3, QL2 HardBody
CARTILAGE_DAMPING = (0.1, 1e-5)  # N s/m, N m s/rad, QL2 HardBody frame / rotary damping
LENGTH_MAX_RATIO = 1.2  # QL2 Contractile: maximum length = 1.2 x length at load
SAGITTAL_NORMAL = np.array([0.0, 1.0, 0.0])

MUSCLES: dict[str, str] = {
    "cricothyroid (pars recta)": "CPR",
    "cricothyroid (pars oblique)": "CPO",
    "interarytenoid (inferior transverse)": "IAT_inf",
    "interarytenoid (superior transverse)": "IAT_sup",
    "interarytenoid (oblique)": "IAO",
    "thyrohyoid (superior fibers)": "TS",
    "thyrohyoid (inferior fibers)": "TI",
    "thyroepiglottic": "TEG",
    "thyroarytenoid (vocalis)": "TV",
    "lateral cricoarytenoid": "LC",
    "posterior cricoarytenoid (oblique fibers)": "PCO",
    "stylopharyngeus": "StyP",
    "sternothyroid": "ST",
    "sternohyoid": "SteH",
    "omohyoid": "OH",
}
"""tissues.csv muscle name -> template name stem (thesis Table A.6 / A.5 abbreviations)."""

LIGAMENTS: dict[str, str] = {
    "cricotracheal ligament": "CTL",
    "cricotracheal ligament posterior": "CTPL",
    "cricotracheal ligament anterior": "CTAL",
    "cricoarytenoid ligament inferior": "CAIL",
    "cricoarytenoid ligament medial": "CAML",
    "cricoarytenoid ligament lateral": "CALL",
    "cricoarytenoid ligament anterior": "CAAL",
    "cricoarytenoid ligament posterior": "CAPL",
    "thyroepiglottic ligament": "TEL",
    "lateral thyrohyoid ligament": "TLL",
    "median thyrohyoid ligament": "TML",
    "thyrohyoid membrane anterosuperior 1": "TAM1",
    "thyrohyoid membrane anterosuperior 2": "TAM2",
    "thyrohyoid membrane posterosuperior 1": "TPM1",
    "thyrohyoid membrane posterosuperior 2": "TPM2",
    "medial cricothyroid ligament": "CML",
    "vocal ligament": "VL",
    "medial hyoepiglottic ligament": "HML",
    "lateral hyoepiglottic ligament": "HLL",
}
"""tissues.csv ligament name -> thesis Table A.7 abbreviation."""

EXCITER_GROUPS: dict[str, tuple[str, ...]] = {
    "CT": ("CPR", "CPO"),
    "TH": ("TS", "TI"),
    "IA": ("IAT", "IAO"),
}
"""Composite exciters (cricothyroid, thyrohyoid, interarytenoids) over the per-abbreviation groups."""

CRICOTHYROID_RANGE_DEG = (-60.0, 60.0)  # tissues.csv min/max angle of the cricothyroid joints


def _to_badin(points: np.ndarray) -> np.ndarray:
    """QL2-frame points (..., 3) -> Badin frame (m)."""
    return apply(QL2_TO_BADIN, np.asarray(points, float))


def build_cartilages() -> dict[str, RigidPart]:
    """The QL2 cartilages as rigid parts: meshes mapped to the Badin frame, pose identity.

    Mass, COM and inertia from the mapped mesh at :data:`CARTILAGE_DENSITY`; the cuneiforms are
    fixed (mass recorded for the report, not simulated).
    """
    parts: dict[str, RigidPart] = {}
    for name in CARTILAGES:
        path = DATA + name + ".obj"
        raw = read_surface(fetch(path))
        mesh = dataclasses.replace(raw, vertices=_to_badin(raw.vertices))
        mass, com, inertia = mass_properties(mesh, CARTILAGE_DENSITY)
        fixed = name in FIXED_CARTILAGES
        parts[name] = RigidPart(
            name=name, mesh=mesh, fixed=fixed, mass=mass, com=com, inertia=inertia, pose=np.eye(4),
            provenance=Provenance(
                (path,), "m", transform="QL2 -> Badin: x = z + 0.1322376, y = x, z = y + 0.0248916 (exact, notes §5.2)",
                matrix=QL2_TO_BADIN,
                notes=f"density {CARTILAGE_DENSITY:g} kg/m^3 (QL2 HardBody)"
                      + ("; fixed as in QL2 Structures (moved only by the mucosa FEM, not built)" if fixed else ""),
            ),
            damping=(0.0, 0.0) if fixed else CARTILAGE_DAMPING, density=CARTILAGE_DENSITY,
            named_poses={"loaded": np.eye(4)},
        )
    return parts


def hyoid_point(world: np.ndarray, hyoid_pose: np.ndarray) -> BodyPoint:
    """A QL2 hyoid point (Badin world, m) on the template hyoid at its rest pose ``hyoid_pose``."""
    inv = np.linalg.inv(hyoid_pose)
    return BodyPoint("hyoid", apply(inv, np.asarray(world, float)))


def _anchor(body: str, world: np.ndarray, hyoid_pose: np.ndarray) -> Anchor:
    if body == "anchor":
        return WorldPoint(np.asarray(world, float))
    if body == "hyoid":
        return hyoid_point(world, hyoid_pose)
    return BodyPoint(body, np.asarray(world, float))  # cartilage frames are world frames at rest


def _known(t: QL2Tissue) -> bool:
    return {t.origin, t.insertion} <= {*CARTILAGES, "hyoid", "anchor"}


def _side(t: QL2Tissue) -> tuple[Side, str]:
    return {"left": ("left", "_L"), "right": ("right", "_R")}.get(t.side, ("mid", ""))


def name_stem(name: str) -> str:
    """A larynx muscle's or ligament's table abbreviation, its exciter group (``IAT_inf``, ``VL_R`` -> ``IAT``, ``VL``)."""
    return name.split("_")[0]


def _selected(tissues: list[QL2Tissue], kind: str, names: dict[str, str]):
    """(tissue, side, template name) of the ``kind`` tissues listed in ``names`` between known bodies."""
    for t in tissues:
        if t.kind == kind and t.name in names and _known(t):
            side, suffix = _side(t)
            yield t, side, names[t.name] + suffix


def build_laryngeal_muscles(tissues: list[QL2Tissue], hyoid_pose: np.ndarray) -> dict[str, Muscle]:
    """The Peck muscles of :data:`MUSCLES` from ``tissues.csv`` (QL2's law, see the module docstring)."""
    out: dict[str, Muscle] = {}
    for t, side, name in _selected(tissues, "muscle", MUSCLES):
        pts = _to_badin(t.points)
        bodies = [t.origin] + ["anchor"] * (len(pts) - 2) + [t.insertion]  # via points: fixed (QL2 particles)
        chain = [_anchor(b, p, hyoid_pose) for b, p in zip(bodies, pts)]
        l0 = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        damping, passive, tendon_ratio, scaling = t.params[:4]
        fmax = scaling * scaling
        law = PeckLaw(l0, LENGTH_MAX_RATIO * l0, tendon_ratio, passive, scaling * damping)
        out[name] = Muscle(
            name=name, structure="larynx", side=side, fascicles=[chain], segment_fmax=[np.full(len(pts) - 1, fmax)],
            fmax=fmax, law=law, full_name=t.name,
            provenance=Provenance((TISSUES,), "m", transform="QL2 -> Badin (exact)", matrix=QL2_TO_BADIN,
                                  notes="QL2 Contractile law: lopt = l0, lmax = 1.2 l0, Fmax = s^2, damping s d"),
        )
    return out


def build_ligaments(tissues: list[QL2Tissue], hyoid_pose: np.ndarray) -> dict[str, Ligament]:
    """The tension-only springs of :data:`LIGAMENTS` from ``tissues.csv`` (stiffness N/m, damping N s/m)."""
    out: dict[str, Ligament] = {}
    for t, _, name in _selected(tissues, "ligament", LIGAMENTS):
        pts = _to_badin(t.points[[0, -1]])
        zero_rest = len(t.params) > 2 and t.params[2] == 0.0
        rest = 0.0 if zero_rest else float(np.linalg.norm(pts[1] - pts[0]))
        out[name] = Ligament(name, (_anchor(t.origin, pts[0], hyoid_pose), _anchor(t.insertion, pts[1], hyoid_pose)),
                             stiffness=t.params[0], rest_length=rest, damping=t.params[1],
                             source=f"{TISSUES}: {t.side + ' ' if t.side else ''}{t.name}")
    return out


def cricothyroid_axis(tissues: list[QL2Tissue]) -> tuple[np.ndarray, np.ndarray]:
    """Point (the mid-sagittal point of the axis) and unit direction (+y) of the cricothyroid hinge, Badin m.

    The axis is the line through the points of the ``tissues.csv`` cricothyroid joints (each joint
    lists two points on it, and the left and right joints lie on one line).
    """
    joints = [t for t in tissues if t.kind == "joint" and t.name.startswith("cricothyroid joint")]
    if not joints:
        raise ValueError(f"{TISSUES}: no cricothyroid joint")
    pts = _to_badin(np.concatenate([j.points for j in joints]))
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre)
    axis = vt[0] * np.sign(vt[0][1])
    origin = centre - axis * (centre[1] / axis[1])  # where the axis crosses y = 0
    return origin, axis


def build_joints(parts: dict[str, RigidPart], tissues: list[QL2Tissue],
                 ligaments: dict[str, Ligament]) -> dict[str, PartJoint]:
    """Planar thyroid and epiglottis, the cricothyroid hinge, free arytenoids held by their
    cricoarytenoid ligaments (see the module docstring)."""
    ct_origin, ct_axis = cricothyroid_axis(tissues)
    ct_range = tuple(float(np.radians(a)) for a in CRICOTHYROID_RANGE_DEG)
    src = "QL2 Structures: FULL_PLANAR_JOINT_X (mid-sagittal plane)"
    joints = {
        "thyroid": PartJoint("thyroid_planar", "thyroid", "world", "planar", parts["thyroid"].com.copy(),
                             SAGITTAL_NORMAL, damping=CARTILAGE_DAMPING, source=src),
        "epiglottis": PartJoint("epiglottis_planar", "epiglottis", "world", "planar", parts["epiglottis"].com.copy(),
                                SAGITTAL_NORMAL, damping=CARTILAGE_DAMPING, source=src),
        "cricoid": PartJoint("cricothyroid", "cricoid", "thyroid", "hinge", ct_origin, ct_axis, range=ct_range,
                             damping=CARTILAGE_DAMPING,
                             source=f"{TISSUES}: cricothyroid joints (axis through both; QL2 compliance not represented)"),
    }
    for side in ("L", "R"):
        name = f"arytenoid_{side}"
        springs = tuple(n for n, lig in ligaments.items() if n.startswith("CA") and n.endswith(f"_{side}")
                        and {a.part for a in lig.ends if isinstance(a, BodyPoint)} == {"cricoid", name})
        joints[name] = PartJoint(f"cricoarytenoid_{side}", name, "cricoid", "free", parts[name].com.copy(),
                                 SAGITTAL_NORMAL, damping=CARTILAGE_DAMPING,
                                 source=f"{TISSUES}: held by the cricoarytenoid ligaments", springs=springs)
    return joints


def build_exciters(muscles: dict[str, Muscle]) -> dict[str, ExciterGroup]:
    """One bilateral exciter per abbreviation (``CPR`` -> ``CPR_L``, ``CPR_R``) and :data:`EXCITER_GROUPS`."""
    groups: dict[str, list[str]] = {}
    for name in muscles:
        groups.setdefault(name_stem(name), []).append(name)
    out = {g: ExciterGroup(g, names, [1.0] * len(names), "larynx") for g, names in groups.items()}
    for g, members in EXCITER_GROUPS.items():
        present = [m for m in members if m in out]
        if present:
            out[g] = ExciterGroup(g, present, [1.0] * len(present), "larynx")
    return out


def build_larynx(hyoid_pose: np.ndarray) -> Template:
    """The larynx fragment: cartilages, joints, muscles, ligaments and exciters (SI, Badin frame).

    ``hyoid_pose`` is the template hyoid's rest pose (4x4 body-local -> world): tissues that end on
    the hyoid attach to it at their QL2 world points.
    """
    parts = build_cartilages()
    tissues = read_ql2_tissues(fetch(TISSUES))
    muscles = build_laryngeal_muscles(tissues, hyoid_pose)
    ligaments = build_ligaments(tissues, hyoid_pose)
    t = Template(name="larynx", rigid=parts, muscles=muscles, ligaments=ligaments,
                 exciters=build_exciters(muscles), joints=build_joints(parts, tissues, ligaments))
    t.notes.append("larynx: QL2 cartilages, point-to-point muscles and ligaments; the laryngeal mucosa FEM, its "
                   "muscles and the pharyngeal constrictors are not built yet (issue 16)")
    return t
