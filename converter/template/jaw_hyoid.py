"""Rigid parts of the template: cranium, maxilla, jaw, hyoid; jaw/hyoid muscles; TMJ; hyoid spring.

Rebuilds ArtiSynth's ``BadinJawHyoid`` (Stavness et al. 2011) in SI units, Badin frame (+x posterior,
+y right, +z up). Sources (fetched at run time, never shipped): the symmetric UBC meshes and
``ubcmarkers.txt`` in ``jawTongue/geometry/``, ``XBadinJawToSymmetric.txt``, and dynjaw's
``muscleInfo.txt`` / ``muscleGroupsInfo.txt``.

Conventions (see the library notes, §3.3): the jaw's pose constants refer to a jaw frame at the COM of
``ubcjaw_symmetric.obj`` (c_sym). With that reference point the tongue rest posture
``tongue_rest_il01.txt`` agrees exactly with the jaw-attached tongue nodes, so frankmj uses it
(ArtiSynth's code uses the teeth-smoothed mesh's COM, 0.74 mm away, which prestrains the tongue).
``RigidPart.pose`` maps body-local (= OBJ) coordinates to world at the rest posture.

Muscle parameters that are not in any data file are literature values (Peck et al. 2000 CSAs x
40 N/cm^2, as used by ArtiSynth's JawModel and listed in thesis Table A.1): see :data:`PECK_PARAMETERS`.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from converter.data import fetch
from converter.errors import FormatError
from converter.geometry import closest_points_on_mesh
from converter.io.points import read_points, read_transform
from converter.io.surface import read_surface
from converter.template.model import (
    BodyPoint,
    CondylarGuide,
    ExciterGroup,
    FrameSpring,
    JawJoint,
    MarkerSet,
    Muscle,
    PeckLaw,
    Provenance,
    RigidPart,
    SurfaceMesh,
    Template,
    UnilateralPlane,
)

GEOM = "jawTongue/geometry/"
MESHES = {
    "cranium": GEOM + "ubccranium_symmetric.obj",
    "maxilla": GEOM + "ubcmaxilla_symmetric_teethsmoothed.obj",
    "jaw": GEOM + "ubcjaw_symmetric_teethsmoothed.obj",
    "hyoid": GEOM + "ubchyoid_symmetric.obj",
}
JAW_REFERENCE_MESH = GEOM + "ubcjaw_symmetric.obj"
MUSCLE_INFO = "dynjaw/geometry/muscleInfo.txt"
MUSCLE_GROUPS = "dynjaw/geometry/muscleGroupsInfo.txt"

# Densities: ArtiSynth converts the nominal masses (jaw 0.2 kg, hyoid 0.01 kg) into densities over
# the volumes of the original dynjaw meshes (jaw_smooth.obj 57 635 mm^3, hyoid_t.obj 2 186 mm^3;
# those meshes are not in the pinned snapshot), then keeps the densities for the UBC meshes.
JAW_DENSITY = 0.2 / 57.635085e-6  # kg/m^3 (3470.1)
HYOID_DENSITY = 0.01 / 2.1859368e-6  # kg/m^3 (4574.7)

# Jaw body-frame poses (translation m, rotation about +y in degrees), BadinJawHyoid constants.
JAW_REST_POSE = (np.array([0.0986508, 0.0, 0.0875041]), 1.6314)
JAW_IP_POSE = (np.array([0.0937687, 0.0, 0.0922142]), 8.2694)

# Body damping (translational N s/m, rotational N m s/rad), JawDemo/BadinJawHyoid.
JAW_DAMPING = (20.0, 2e-4)
HYOID_DAMPING = (10.0, 1e-4)
PECK_DAMPING = 1.0  # N s/m
PASSIVE_FRACTION = 0.015

# Hyoid-maxilla frame spring: 8 springs of 220 N/m; rotational stiffness k * L / 2 with L the largest
# hyoid bounding-box extent, a formula ArtiSynth evaluates in mm (hence the 1e-3 in SI).
HYOID_SPRING_K = 8 * 220.0


@dataclass(frozen=True)
class PeckParameters:
    """Literature parameters of one jaw/hyoid muscle (Peck et al. 2000; thesis Table A.1).

    ``lmax_over_lopt`` is the ratio of the maximum to the optimal length used by ArtiSynth's JawModel;
    the absolute lengths are set from the model's geometry at the intercuspal pose.
    """

    fmax: float  # N
    tendon_ratio: float
    lmax_over_lopt: float


PECK_PARAMETERS: dict[str, PeckParameters] = {
    "at": PeckParameters(158.0, 0.50, 95.92 / 75.54),
    "mt": PeckParameters(95.6, 0.48, 93.36 / 65.81),
    "pt": PeckParameters(75.6, 0.51, 101.08 / 77.11),
    "sm": PeckParameters(190.4, 0.46, 66.88 / 51.46),
    "dm": PeckParameters(81.6, 0.29, 44.85 / 29.07),
    "mp": PeckParameters(174.8, 0.64, 50.63 / 40.51),
    "sp": PeckParameters(66.9 / 0.7 * 0.3, 0.0, 37.7 / 27.7),
    "ip": PeckParameters(66.9, 0.0, 41.5 / 31.5),
    "ad": PeckParameters(40.0, 0.0, 45.1 / 35.1),
    "pd": PeckParameters(40.0, 0.0, 45.1 / 35.1),
    "am": PeckParameters(177.0 / 100.0 / 2.0 * 40.0, 0.0, 45.1 / 35.1),
    "pm": PeckParameters(177.0 / 100.0 / 2.0 * 40.0, 0.0, 45.1 / 35.1),
    "gh": PeckParameters(80.0 / 100.0 * 40.0, 0.0, 45.1 / 35.1),
    "sh": PeckParameters(0.39 * 40.0, 0.0, 45.1 / 35.1),
}
"""Jaw/hyoid muscles in ``ubcmarkers.txt`` order (lines 4k+1..4k+4 are l-origin, l-insertion,
r-origin, r-insertion of the k-th muscle)."""

# Muscles ArtiSynth disables when the FEM tongue (which has its own GH and MH) is present.
DISABLED_WITH_TONGUE = ("gh", "am", "pm")

# Names of ubcmarkers.txt lines 57..96 (after the 56 muscle lines), in file order.
OTHER_MARKERS: tuple[tuple[str, str], ...] = (
    ("lth_origin", "hyoid"), ("rth_origin", "hyoid"), ("lsteh_origin", "hyoid"),
    ("rsteh_origin", "hyoid"), ("loh_origin", "hyoid"), ("roh_origin", "hyoid"),
    *((f"lthMem{i}_origin", "hyoid") for i in range(10)),
    *((f"rthMem{i}_origin", "hyoid") for i in range(10)),
    ("lphc_origin", "hyoid"), ("rphc_origin", "hyoid"),
    ("lowerincisor", "jaw"), ("ltmj", "jaw"), ("rtmj", "jaw"), ("upperincisor", "maxilla"),
    ("hyoidRefMarker", "hyoid"), ("jawCom", "jaw"), ("hyoidCom", "hyoid"), ("lbite", "jaw"),
    ("rbite", "jaw"), ("hyoidRef", "hyoid"), ("rightbolusContactPoint", "jaw"),
    ("leftbolusContactPoint", "jaw"),
)

# TMJ (JawModel): condyle slides 12 mm forward and 5 mm down on a cubic whose end "slopes" are the
# numbers 40 deg and 10 deg converted to radians (ArtiSynth uses them as slope values, notes §5).
TMJ_TRAVEL = 0.012  # m
TMJ_DROP = 0.005  # m
TMJ_SLOPES = (np.radians(40.0), np.radians(10.0))
BITE_CANT_DEG = 8.0
LATERAL_WALL_DEG = 1.0


def pose_matrix(translation: np.ndarray, angle_deg: float, reference: np.ndarray) -> np.ndarray:
    """4x4 map x -> R_y(angle) (x - reference) + translation (body frame at ``reference``)."""
    R = Rotation.from_euler("y", angle_deg, degrees=True).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = translation - R @ reference
    return T


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 homogeneous transform to (..., 3) points."""
    return points @ T[:3, :3].T + T[:3, 3]


def _trimesh(mesh: SurfaceMesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)


def mass_properties(mesh: SurfaceMesh, density: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), COM (m) and inertia about the COM (kg m^2) of a mesh at uniform density.

    Uses the divergence theorem over the triangles, as ArtiSynth does, so open meshes (the UBC hyoid)
    get the same values as in ArtiSynth.
    """
    tm = _trimesh(mesh)
    props = trimesh.triangles.mass_properties(tm.triangles, density=density, skip_inertia=False)
    return float(props.mass), np.asarray(props.center_mass), np.asarray(props.inertia)


def read_muscle_info(path) -> dict[str, tuple[str, str, str]]:
    """dynjaw ``muscleInfo.txt``: name -> (origin body, insertion body, full name)."""
    out: dict[str, tuple[str, str, str]] = {}
    for lineno, line in enumerate(open(path, encoding="utf-8"), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = shlex.split(line)
        if len(parts) != 5:
            raise FormatError(path, f"expected 'name origin insertion paired \"Full name\"', got {line.strip()!r}", lineno)
        out[parts[0]] = (parts[1], parts[2], parts[4])
    return out


def read_muscle_groups(path) -> list[tuple[str, str, list[str]]]:
    """dynjaw ``muscleGroupsInfo.txt``: rows of (group, full name, members)."""
    out = []
    for lineno, line in enumerate(open(path, encoding="utf-8"), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = shlex.split(line)
        if len(parts) < 3:
            raise FormatError(path, "expected 'group \"Full name\" member ...'", lineno)
        out.append((parts[0], parts[1], parts[2:]))
    return out


# ---------------------------------------------------------------------------------------------
# Markers


def _marker_table(info: dict[str, tuple[str, str, str]]) -> list[tuple[str, str]]:
    """(name, body) of the 96 ``ubcmarkers.txt`` lines, in file order."""
    rows: list[tuple[str, str]] = []
    for m in PECK_PARAMETERS:
        origin, insertion, _ = info[m]
        for side in "lr":
            rows += [(f"{side}{m}_origin", origin), (f"{side}{m}_insertion", insertion)]
    return rows + list(OTHER_MARKERS)


def _mirror_partner(name: str) -> str | None:
    """The right-side master of a left marker (``l...`` -> ``r...``, ``left...`` -> ``right...``)."""
    if name.startswith("left"):
        return "right" + name[4:]
    if name.startswith("l"):
        return "r" + name[1:]
    return None


def build_markers(meshes: dict[str, SurfaceMesh], info: dict[str, tuple[str, str, str]]) -> dict[str, BodyPoint]:
    """The 96 named jaw/hyoid/maxilla/cranium markers in body-local (OBJ) coordinates, m.

    Reproduces ``BadinJawHyoid.updateMarkerPositions``: jaw and hyoid markers are moved by
    ``XBadinJawToSymmetric.txt`` (translation in mm); every left marker is replaced by its right
    partner mirrored in y = 0 (unpaired markers get y = 0); then every jaw/hyoid marker except the
    ``*tmj`` and ``*Com`` points is projected onto its mesh.
    """
    path = fetch(GEOM + "ubcmarkers.txt")
    raw = read_points(path, expected_rows=96)
    table = _marker_table(info)
    X = read_transform(fetch(GEOM + "XBadinJawToSymmetric.txt"))
    X = X.copy()
    X[:3, 3] *= 1e-3  # mm -> m
    pos = {name: raw[i].copy() for i, (name, _) in enumerate(table)}
    body = dict(table)
    for name, b in table:
        if b in ("jaw", "hyoid"):
            pos[name] = apply(X, pos[name])
    names = [n for n, _ in table]
    left_of = {n: p for n in names if (p := _mirror_partner(n)) in pos}
    right_masters = set(left_of.values())
    for name in names:
        if name in left_of:
            pos[name] = pos[left_of[name]] * np.array([1.0, -1.0, 1.0])
        elif name not in right_masters:
            pos[name] = pos[name] * np.array([1.0, 0.0, 1.0])  # unpaired: onto the mid-sagittal plane
    for b in ("jaw", "hyoid"):
        proj = [n for n in names if body[n] == b and not (n.endswith("tmj") or n.endswith("Com"))]
        closest, _, _ = closest_points_on_mesh(np.array([pos[n] for n in proj]), meshes[b].vertices, meshes[b].faces)
        for n, p in zip(proj, closest):
            pos[n] = np.asarray(p)
    return {n: BodyPoint(body[n], pos[n]) for n in names}


# ---------------------------------------------------------------------------------------------
# Bodies


def build_rigid_parts() -> tuple[dict[str, RigidPart], np.ndarray]:
    """Cranium, maxilla (fixed), jaw and hyoid with mass properties and rest poses.

    Returns the parts and the jaw's IP pose (4x4, body-local -> world).
    """
    meshes = {name: read_surface(fetch(p)) for name, p in MESHES.items()}
    ref_mesh = read_surface(fetch(JAW_REFERENCE_MESH))
    _, c_sym, _ = mass_properties(ref_mesh, 1.0)
    T_rest = pose_matrix(JAW_REST_POSE[0], JAW_REST_POSE[1], c_sym)
    T_ip = pose_matrix(JAW_IP_POSE[0], JAW_IP_POSE[1], c_sym)
    parts: dict[str, RigidPart] = {}
    for name in ("cranium", "maxilla"):
        parts[name] = RigidPart(
            name=name, mesh=meshes[name], fixed=True, mass=0.0, com=np.zeros(3), inertia=np.zeros((3, 3)),
            pose=np.eye(4), provenance=Provenance((MESHES[name],), "m"),
        )
    m, com, inertia = mass_properties(meshes["jaw"], JAW_DENSITY)
    parts["jaw"] = RigidPart(
        name="jaw", mesh=meshes["jaw"], fixed=False, mass=m, com=com, inertia=inertia, pose=T_rest,
        provenance=Provenance(
            (MESHES["jaw"], JAW_REFERENCE_MESH), "m",
            transform="rest pose: R_y(1.6314 deg)(x - c_sym) + (0.0986508, 0, 0.0875041) m, c_sym = COM of ubcjaw_symmetric.obj",
            matrix=T_rest,
        ),
        damping=JAW_DAMPING, density=JAW_DENSITY, named_poses={"rest": T_rest, "ip": T_ip},
    )
    m, com, inertia = mass_properties(meshes["hyoid"], HYOID_DENSITY)
    parts["hyoid"] = RigidPart(
        name="hyoid", mesh=meshes["hyoid"], fixed=False, mass=m, com=com, inertia=inertia, pose=np.eye(4),
        provenance=Provenance((MESHES["hyoid"],), "m", transform="identity (loaded pose); the tongue sets the rest pose"),
        damping=HYOID_DAMPING, density=HYOID_DENSITY, named_poses={"loaded": np.eye(4)},
    )
    return parts, T_ip


def _world_at_ip(point: BodyPoint, T_ip: np.ndarray) -> np.ndarray:
    """World position with the jaw at IP and every other body at its loaded (identity) pose."""
    return apply(T_ip, point.local) if point.part == "jaw" else np.asarray(point.local)


def build_jaw_muscles(markers: dict[str, BodyPoint], T_ip: np.ndarray,
                      info: dict[str, tuple[str, str, str]], with_tongue: bool) -> dict[str, Muscle]:
    """The 28 Peck muscles; optimal length = length at the IP jaw pose (hyoid at its loaded pose)."""
    out: dict[str, Muscle] = {}
    for m, par in PECK_PARAMETERS.items():
        for side in "lr":
            name = f"{side}{m}"
            o, i = markers[f"{name}_origin"], markers[f"{name}_insertion"]
            lopt = float(np.linalg.norm(_world_at_ip(o, T_ip) - _world_at_ip(i, T_ip)))
            law = PeckLaw(lopt, lopt * par.lmax_over_lopt, par.tendon_ratio, PASSIVE_FRACTION, PECK_DAMPING)
            out[name] = Muscle(
                name=name, structure="jaw", side="left" if side == "l" else "right",
                fascicles=[[o, i]], segment_fmax=[np.array([par.fmax])], fmax=par.fmax, law=law,
                enabled=not (with_tongue and m in DISABLED_WITH_TONGUE), full_name=info[m][2],
                provenance=Provenance((GEOM + "ubcmarkers.txt", MUSCLE_INFO), "m",
                                      notes="Peck et al. 2000 parameters; lopt at IP"),
            )
    return out


def build_jaw_exciters(muscles: dict[str, Muscle]) -> dict[str, ExciterGroup]:
    """``bi_<m>`` per muscle and the dynjaw groups (l/r/bi) whose targets all exist."""
    out: dict[str, ExciterGroup] = {}
    for m in PECK_PARAMETERS:
        out[f"bi_{m}"] = ExciterGroup(f"bi_{m}", [f"l{m}", f"r{m}"], [1.0, 1.0], "jaw")
    known = {m for m in PECK_PARAMETERS}
    for group, _full, members in read_muscle_groups(fetch(MUSCLE_GROUPS)):
        if not all(x in known for x in members):
            continue  # e.g. infrahyoid: its muscles were removed with the larynx
        for side in "lr":
            out[f"{side}{group}"] = ExciterGroup(f"{side}{group}", [f"{side}{x}" for x in members],
                                                 [1.0] * len(members), "jaw")
        out[f"bi_{group}"] = ExciterGroup(f"bi_{group}", [f"l{group}", f"r{group}"], [1.0, 1.0], "jaw")
        known.add(group)
    return out


def _plane_normal(*rotations: tuple[str, float]) -> np.ndarray:
    """z axis of a composition of elementary rotations (ArtiSynth's PlanarConnector normal)."""
    R = np.eye(3)
    for axis, deg in rotations:
        R = R @ Rotation.from_euler(axis, deg, degrees=True).as_matrix()
    return R[:, 2]


def tmj_coefficients() -> tuple[float, float, float]:
    """Cubic f(s) = a1 s + a2 s^2 + a3 s^3 (SI) with f(0)=0, f'(0)=-slope0, f(L)=-drop, f'(L)=-slope1."""
    L, d = TMJ_TRAVEL, TMJ_DROP
    s0, s1 = TMJ_SLOPES
    a1 = -s0
    A = np.array([[L**2, L**3], [2 * L, 3 * L**2]])
    a2, a3 = np.linalg.solve(A, [-d - a1 * L, -s1 - a1])
    return float(a1), float(a2), float(a3)


def build_jaw_joint(markers: dict[str, BodyPoint], T_ip: np.ndarray) -> JawJoint:
    """Curved TMJ guides and unilateral planes, all defined with the jaw at IP (notes §5)."""
    coeffs = tmj_coefficients()
    guides, planes = [], []
    r_tmj = (("z", -90.0), ("x", 220.0))
    for side, sign in (("l", 1.0), ("r", -1.0)):
        cond = markers[f"{side}tmj"]
        o = apply(T_ip, cond.local)
        guides.append(CondylarGuide(f"{side.upper()}TMJ", cond.local, o, coeffs, TMJ_TRAVEL))
        planes.append(UnilateralPlane(f"{side.upper()}POST", cond.local, o,
                                      _plane_normal(*r_tmj, ("x", 180.0), ("z", 0.0), ("x", 90.0))))
        planes.append(UnilateralPlane(f"{side.upper()}LTRL", cond.local, o,
                                      _plane_normal(*r_tmj, ("z", -sign * LATERAL_WALL_DEG), ("z", 180.0), ("y", sign * 90.0))))
        planes.append(UnilateralPlane(f"{side.upper()}MED", cond.local, o,
                                      -_plane_normal(*r_tmj, ("z", -sign * LATERAL_WALL_DEG), ("z", 180.0), ("y", sign * 90.0)),
                                      enabled=False))
        bite = markers[f"{side}bite"]
        planes.append(UnilateralPlane(f"{side.upper()}BITE", bite.local, apply(T_ip, bite.local),
                                      _plane_normal(("z", -90.0), ("x", 180.0), ("y", sign * BITE_CANT_DEG))))
    return JawJoint(guides, planes, T_ip, source="dynjaw JawModel constraints at the intercuspal pose")


def build_hyoid_spring(hyoid: RigidPart) -> FrameSpring:
    """The hyoid-maxilla 6-DOF spring, at rest at the hyoid's loaded pose."""
    extent = float(np.ptp(hyoid.mesh.vertices, axis=0).max())
    k_rot = HYOID_SPRING_K * (extent * 1e3) / 2.0 * 1e-6  # evaluated in mN mm/rad, converted to N m/rad
    return FrameSpring("hyoid_maxilla", "hyoid", "maxilla", HYOID_SPRING_K, k_rot, np.eye(4))


def build_jaw_hyoid(with_tongue: bool = True) -> Template:
    """The rigid jaw-hyoid fragment of the template (parts, muscles, exciters, TMJ, spring, markers)."""
    parts, T_ip = build_rigid_parts()
    info = read_muscle_info(fetch(MUSCLE_INFO))
    markers = build_markers({k: p.mesh for k, p in parts.items()}, info)
    muscles = build_jaw_muscles(markers, T_ip, info, with_tongue)
    named = {n: p for n, p in markers.items() if not (n.endswith("_origin") or n.endswith("_insertion"))}
    t = Template(name="jaw_hyoid", rigid=parts, muscles=muscles, exciters=build_jaw_exciters(muscles),
                 jaw_joint=build_jaw_joint(markers, T_ip),
                 springs={"hyoid_maxilla": build_hyoid_spring(parts["hyoid"])},
                 markers={"jaw_hyoid": MarkerSet("jaw_hyoid", dict(named)),
                          "muscle_points": MarkerSet("muscle_points", {n: p for n, p in markers.items() if n not in named})})
    if with_tongue:
        t.notes.append("jaw muscles " + ", ".join(f"l{m}/r{m}" for m in DISABLED_WITH_TONGUE)
                       + " disabled: the FEM tongue has its own GH and MH (as in ArtiSynth's BadinJawHyoidTongue)")
    return t
