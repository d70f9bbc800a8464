"""Typed data model of a FRANK-like upper-airway template.

Conventions used by every class here:

* **Frame**: the Badin/UBC CT frame: +x posterior, +y the subject's right (left is -y), +z superior;
  the mid-sagittal plane is y = 0.
* **Units**: SI throughout (metres, kilograms, seconds, newtons, pascals).
* **Rigid parts** keep their mesh in *body-local* coordinates, which are world coordinates at the
  part's *loaded* pose (the pose of the OBJ file). ``RigidPart.pose`` maps body-local coordinates to
  world coordinates at the template's rest posture.
* **Soft parts** store node positions in world coordinates at the rest posture, which is also the
  reference (stress-free) configuration. Cells use the node orders documented in
  :mod:`converter.io.volume` (tet; pyramid; wedge I J K M N O; hex ANSYS/VTK I..P).

Every part carries a :class:`Provenance` that names its source files and the transform applied.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from converter.io.surface import SurfaceMesh  # (vertices (V,3) m, faces (F,3)); re-exported

Side = Literal["left", "right", "mid"]


@dataclass(frozen=True)
class Provenance:
    """Where a piece of the template comes from and what was done to it.

    ``matrix`` is the 4x4 applied to the source coordinates *after* converting them from
    ``source_units`` to metres (identity when the file is already in the template frame).
    """

    sources: tuple[str, ...]
    source_units: str
    transform: str = "identity"
    matrix: np.ndarray = field(default_factory=lambda: np.eye(4))
    notes: str = ""

    def to_dict(self) -> dict:
        return {
            "sources": list(self.sources),
            "source_units": self.source_units,
            "transform": self.transform,
            "matrix": np.asarray(self.matrix).round(12).tolist(),
            "notes": self.notes,
        }


# ---------------------------------------------------------------------------------------------
# Parts


@dataclass
class RigidPart:
    """A bone or cartilage.

    Attributes:
        mesh: surface in body-local coordinates (= world coordinates at the loaded pose), m.
        fixed: True for parts welded to the world (cranium, maxilla).
        mass: kg.
        com: centre of mass in body-local coordinates, m.
        inertia: 3x3 inertia tensor about the COM, body-local axes, kg m^2.
        pose: 4x4 body-local -> world at the template rest posture.
        damping: translational (N s/m) and rotational (N m s/rad) body damping.
    """

    name: str
    mesh: SurfaceMesh
    fixed: bool
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    pose: np.ndarray
    provenance: Provenance
    damping: tuple[float, float] = (0.0, 0.0)
    density: float | None = None
    named_poses: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class Material:
    """Constitutive law of a soft part (SI).

    ``kind`` is ``"mooney_rivlin"`` (C10, C20, C01 and bulk modulus), ``"linear"`` (Young's modulus,
    Poisson's ratio) or ``"neo_hookean"``. Rayleigh damping: mass-proportional ``alpha`` (1/s) and
    stiffness-proportional ``beta`` (s). ``incompressible`` records whether the source enforced
    volume preservation as a hard constraint.
    """

    kind: Literal["mooney_rivlin", "linear", "neo_hookean"]
    density: float
    c10: float = 0.0
    c01: float = 0.0
    c20: float = 0.0
    bulk_modulus: float = 0.0
    young: float = 0.0
    poisson: float = 0.0
    rayleigh_alpha: float = 0.0
    rayleigh_beta: float = 0.0
    incompressible: bool = False
    source: str = ""

    @property
    def shear_modulus(self) -> float:
        """Small-strain shear modulus mu in Pa."""
        if self.kind == "linear":
            return self.young / (2.0 * (1.0 + self.poisson))
        return 2.0 * (self.c10 + self.c01)


@dataclass
class SoftPart:
    """A finite-element soft tissue.

    Attributes:
        nodes: (N,3) rest/reference positions in world coordinates, m. May include nodes that belong
            to no element (e.g. the tongue's two styloid points).
        cells: element connectivity by type ("tet", "pyramid", "wedge", "hex"), 0-based.
        node_sets: named node index sets (e.g. "styloid", "fixed").
        element_sets: named element index sets, as (type, indices) pairs.
    """

    name: str
    nodes: np.ndarray
    cells: dict[str, np.ndarray]
    material: Material
    provenance: Provenance
    node_sets: dict[str, np.ndarray] = field(default_factory=dict)
    element_sets: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    inverted_handling: str = ""
    configurations: dict[str, np.ndarray] = field(default_factory=dict)
    """Other named node configurations (N,3) in m, e.g. the source file's own node positions."""

    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def n_elements(self) -> int:
        return int(sum(len(c) for c in self.cells.values()))

    def element_nodes(self) -> np.ndarray:
        """Sorted unique indices of the nodes that belong to at least one element."""
        return np.unique(np.concatenate([c.ravel() for c in self.cells.values()]))


# ---------------------------------------------------------------------------------------------
# Anchors: where a muscle point, marker or ligament end sits


@dataclass(frozen=True)
class BodyPoint:
    """A point fixed on a rigid part, in its body-local coordinates (m)."""

    part: str
    local: np.ndarray


@dataclass(frozen=True)
class NodePoint:
    """A node of a soft part (0-based index)."""

    part: str
    node: int


@dataclass(frozen=True)
class EmbeddedPoint:
    """A point inside a soft part, as weights over element nodes (barycentric / shape functions).

    ``nodes`` and ``weights`` have equal length and the weights sum to 1; ``rest`` is the world
    position at the rest posture (m).
    """

    part: str
    nodes: np.ndarray
    weights: np.ndarray
    rest: np.ndarray

    @property
    def dominant_node(self) -> int:
        """The node of the largest weight (the MJCF writer attaches the point to its body)."""
        return int(self.nodes[int(np.argmax(self.weights))])


@dataclass(frozen=True)
class WorldPoint:
    """A point fixed in the world frame (m)."""

    position: np.ndarray


Anchor = BodyPoint | NodePoint | EmbeddedPoint | WorldPoint


# ---------------------------------------------------------------------------------------------
# Muscles, ligaments, exciters


@dataclass(frozen=True)
class PeckLaw:
    """Peck et al. (2000) axial muscle law (thesis eqs. 2.5-2.6).

    With l the current length, lopt the optimal length, r the tendon ratio and
    l~ = (l - lopt r) / (lopt (1 - r)):

    * active force  Fmax a 1/2 (1 + cos(2 pi l~)) for 0.5 < l~ < 1.5, else 0;
    * passive force Fmax passive_fraction (l - lopt)/(lmax - lopt) for lopt < l < lmax,
      Fmax passive_fraction for l >= lmax, 0 below lopt;
    * damping force damping * dl/dt.

    Lengths in m, damping in N s/m.
    """

    opt_length: float
    max_length: float
    tendon_ratio: float
    passive_fraction: float = 0.015
    damping: float = 0.0

    def active(self, length: np.ndarray) -> np.ndarray:
        """Normalised active force-length factor in [0, 1] (multiply by Fmax a)."""
        lopt, r = self.opt_length, self.tendon_ratio
        ln = (np.asarray(length, float) - lopt * r) / (lopt * (1.0 - r))
        out = 0.5 * (1.0 + np.cos(2.0 * np.pi * ln))
        return np.where((ln > 0.5) & (ln < 1.5), out, 0.0)

    def passive(self, length: np.ndarray) -> np.ndarray:
        """Normalised passive force in [0, passive_fraction] (multiply by Fmax)."""
        l = np.asarray(length, float)
        ramp = (l - self.opt_length) / (self.max_length - self.opt_length)
        return self.passive_fraction * np.clip(ramp, 0.0, 1.0)


@dataclass
class Muscle:
    """A muscle as one or more fascicles, each a chain of anchors.

    Each consecutive anchor pair of a fascicle is one *fibre segment*; ``segment_fmax[f][k]`` is the
    maximum force (N) of segment k of fascicle f. A jaw muscle is one fascicle of two body points.
    ``law`` is a :class:`PeckLaw` (force depends on length) or ``None`` for the ArtiSynth
    constant-force line fibres (F = Fmax a). ``fmax`` is the bundle's nominal maximum force (N).
    ``elements`` lists the soft-part elements of the bundle (type, indices), used for activation
    stiffening.
    """

    name: str
    structure: str
    side: Side
    fascicles: list[list[Anchor]]
    segment_fmax: list[np.ndarray]
    fmax: float
    law: PeckLaw | None = None
    elements: tuple[str, np.ndarray] | None = None
    enabled: bool = True
    full_name: str = ""
    provenance: Provenance | None = None

    @property
    def n_segments(self) -> int:
        return int(sum(len(f) - 1 for f in self.fascicles))


@dataclass
class Ligament:
    """A passive tension-only spring between two anchors: F = stiffness max(l - rest_length, 0)."""

    name: str
    ends: tuple[Anchor, Anchor]
    stiffness: float
    rest_length: float
    damping: float = 0.0
    source: str = ""


@dataclass
class ExciterGroup:
    """A named excitation that drives muscles and/or other groups with gains (excitations add)."""

    name: str
    targets: list[str]
    gains: list[float]
    structure: str = ""


# ---------------------------------------------------------------------------------------------
# Joints and springs


@dataclass(frozen=True)
class CondylarGuide:
    """A curved TMJ guide: the condyle point stays on a cubic cylinder (extruded along world y).

    In the guide frame D (origin ``origin`` = condyle at the intercuspal pose, world axes), the profile
    is x_D = -s, z_D = f(s) = a1 s + a2 s^2 + a3 s^3 for 0 <= s <= ``s_max`` (SI: a2 in 1/m, a3 in
    1/m^2); beyond the ends the first/last segments continue as planes. ``point`` is the condyle
    point on the jaw in body-local coordinates.
    """

    name: str
    point: np.ndarray
    origin: np.ndarray
    coefficients: tuple[float, float, float]
    s_max: float
    bilateral: bool = True

    def profile(self, s: np.ndarray) -> np.ndarray:
        """World points of the guide curve at arc parameters ``s`` (m), in the y = origin plane."""
        s = np.asarray(s, float)
        a1, a2, a3 = self.coefficients
        z = a1 * s + a2 * s**2 + a3 * s**3
        return self.origin + np.stack([-s, np.zeros_like(s), z], axis=-1)


@dataclass(frozen=True)
class UnilateralPlane:
    """A one-sided plane on the world: the jaw point must satisfy normal . (p - origin) >= 0."""

    name: str
    point: np.ndarray
    origin: np.ndarray
    normal: np.ndarray
    enabled: bool = True


@dataclass(frozen=True)
class FrameSpring:
    """A 6-DOF spring between two parts (force k dp, moment k_rot theta axis), at rest at ``rest_pose``
    (4x4 world pose of ``part_a``'s body frame)."""

    name: str
    part_a: str
    part_b: str
    stiffness: float
    rot_stiffness: float
    rest_pose: np.ndarray


@dataclass(frozen=True)
class PartJoint:
    """The joint that carries a rigid part relative to its parent (another rigid part or the world).

    Defined at the template rest posture, in world coordinates (m): ``origin`` is a point on the
    joint axis (hinge) or the rotation centre (planar, free); ``axis`` is the hinge axis or the
    normal of the plane of motion (unit vector). Kinds:

    * ``"hinge"``: one rotation about ``axis`` through ``origin``, limited to ``range`` (rad,
      positive = right-handed about ``axis``; None = unlimited).
    * ``"planar"``: translation in the plane normal to ``axis`` and rotation about ``axis``
      (ArtiSynth's FullPlanarJoint; 3 DOF).
    * ``"free"``: 6 DOF relative to the parent (what holds the part are springs and muscles).

    ``damping`` is (translational N s/m, rotational N m s/rad) on the joint's DOFs. ``springs``
    names zero-rest-length ligaments between the part and its parent (coincident ends at rest) that
    act as this joint's stiffness (a free joint held by them, like QL2's cricoarytenoid joint).
    """

    name: str
    part: str
    parent: str
    kind: Literal["hinge", "planar", "free"]
    origin: np.ndarray
    axis: np.ndarray
    range: tuple[float, float] | None = None
    damping: tuple[float, float] = (0.0, 0.0)
    source: str = ""
    springs: tuple[str, ...] = ()


@dataclass
class JawJoint:
    """The jaw's constraints: two curved condylar guides and unilateral planes (defined at IP)."""

    guides: list[CondylarGuide]
    planes: list[UnilateralPlane]
    ip_pose: np.ndarray
    source: str = ""


# ---------------------------------------------------------------------------------------------
# Attachments, markers, skin


@dataclass
class Attachment:
    """Nodes of a soft part bound to another part.

    ``kind`` is ``"rigid"`` (welded to rigid part ``target``; ``local`` holds their body-local
    coordinates, m), ``"fixed"`` (fixed in the world; ``target`` = "world"), or ``"embedded"``
    (inside soft part ``target``; ``embedding`` gives node weights per attached node).
    """

    name: str
    part: str
    nodes: np.ndarray
    target: str
    kind: Literal["rigid", "fixed", "embedded"]
    local: np.ndarray | None = None
    embedding: list[EmbeddedPoint] | None = None
    source: str = ""


@dataclass
class MarkerSet:
    """Named tracking or landmark points."""

    name: str
    markers: dict[str, Anchor]


@dataclass
class SkinSurface:
    """A surface that follows its master parts by distance-weighted skinning (thesis eq. 2.7).

    ``weights`` (V, M) are the normalised per-vertex weights of the masters ``masters`` (part names);
    for soft masters ``embeddings[m]`` gives the nearest-point node weights of every vertex.
    """

    name: str
    mesh: SurfaceMesh
    masters: list[str]
    weights: np.ndarray
    embeddings: dict[str, list[EmbeddedPoint]] = field(default_factory=dict)
    provenance: Provenance | None = None


# ---------------------------------------------------------------------------------------------
# The template


@dataclass
class Template:
    """The assembled template: parts, function (muscles, joints, attachments) and markers."""

    name: str
    rigid: dict[str, RigidPart] = field(default_factory=dict)
    soft: dict[str, SoftPart] = field(default_factory=dict)
    muscles: dict[str, Muscle] = field(default_factory=dict)
    ligaments: dict[str, Ligament] = field(default_factory=dict)
    exciters: dict[str, ExciterGroup] = field(default_factory=dict)
    attachments: dict[str, Attachment] = field(default_factory=dict)
    jaw_joint: JawJoint | None = None
    springs: dict[str, FrameSpring] = field(default_factory=dict)
    joints: dict[str, PartJoint] = field(default_factory=dict)
    markers: dict[str, MarkerSet] = field(default_factory=dict)
    skins: dict[str, SkinSurface] = field(default_factory=dict)
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.8]))
    notes: list[str] = field(default_factory=list)

    def part_names(self) -> list[str]:
        return [*self.rigid, *self.soft]
