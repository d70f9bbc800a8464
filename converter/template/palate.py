"""The soft palate (velum) of the FRANK template: FEM, muscles, attachments, exciters.

Variant chosen: ``palate/geometry/softPalate_adjustV1.{node,elem}`` (ANSYS, mm, Badin frame,
1309 nodes, 4119 linear tets) with the muscle landmarks of ``palate/landmarks_v4/`` (Amira
landmark sets + ``.bundle`` segment lists, mm, Badin frame), i.e. the inputs of ArtiSynth's older
``palate/SoftPalateModel`` (which loads the near-identical ``softPalate_v2_smoothed`` mesh, not in
our registry). Why not palateV2 (``softPalate_v9.3q_tetgen``, the mesh FRANK's ancestors load):

* palateV2's muscle polylines exist only as coordinates hard-coded in Java
  (``SoftPalateMuscles.java``); we may not transcribe them, and the landmarks_v4 sets do not fit
  that mesh (up to 27 mm of the levator and 7 mm of the palatoglossus lie outside it, which also
  reaches only z = 130 mm while the levator rises to the skull base at z ~ 152 mm);
* the landmarks_v4 sets fit adjustV1: of the 187 bundle points, 168 are inside, all others within
  3.3 mm of its surface, except the pharyngeal-wall anchor (unused by the bundle file).

The price is mesh quality: adjustV1 has mean ratio 48 % (palateV2 v9.3q: 66 %, thesis Table 3.6:
71.14 %), with 17 folded tets and one flat tet (see ``inverted_handling``).

Frame and units: all returned coordinates are metres in the Badin frame (files are mm; the only
transform is the scale 1e-3 at the reader edge).

Muscles (thesis Table A.4: Fmax, ℓ0, Lopt = 1.00 ℓ0, Lmax = 2.00 ℓ0, tendon ratio 0, Peck law with
passive fraction 0.5, damping 0) -- one :class:`~converter.template.model.Muscle` per side:

* LVP (levator veli palatini, 2 strands), MU (musculus uvulae, 1 strand at y = -/+2 mm),
  PGA / PGP (palatoglossus: the landmark bundle's two strands, the anterior = smaller mean x),
  PP (palatopharyngeus, 2 strands, each continued to the fixed pharyngeal-wall anchor, as
  ArtiSynth's 3-point ``palatopharyngeus`` muscle), TVP (tensor veli palatini, 2 strands converging on
  the hamulus).
* Fascicles are the chains of the ``.bundle`` segment lists. ``Lopt`` / ``Lmax`` use *our* rest
  length (the fascicle length; the landmarks are not those of FRANK, so the table's ℓ0 is reported
  for comparison only), as ArtiSynth sets Lopt to the rest length.
* Fmax is per side (the thesis lists the right half); parallel fascicles share it equally and
  every segment of a fascicle carries its fascicle's share.

Anchors: a landmark inside the FEM -> :class:`EmbeddedPoint` (tet barycentric); a landmark outside
but within :data:`SNAP_TOL` of the surface -> EmbeddedPoint at its projection onto the surface (as
ArtiSynth projects outside markers onto the nearest surface element); the hamulus (TVP
convergence point) and the pharyngeal-wall anchor -> fixed :class:`WorldPoint` (fixed particles in
ArtiSynth). The inferior end of each palatoglossus strand (by the tongue) is re-bound to its
nearest FEM node (ArtiSynth re-binds them to FEM nodes attached to the tongue) -> :class:`NodePoint`,
and those nodes form the attachment ``soft_palate_tongue`` (kind "embedded", target "tongue",
``embedding=None``: deferred until a tongue exists; :func:`resolve_tongue_attachment` fills it).

Boundary conditions (as ``SoftPalateModel.anchorPalate``): nodes with x < 96.5 mm and z > 121 mm
(the hard-palate edge) are welded to the maxilla (rigid, body-local = world at the maxilla's
identity rest pose); nodes with z > 150 mm (the levator origin at the skull base) are fixed.

Material: thesis Table 2.2, linear E = 500 Pa, nu = 0.4995, rho = 1040 kg/m^3 (``material="thesis"``,
default). ArtiSynth's palate models use E = 15 kPa, nu = 0.49 (``material="artisynth"``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from converter.data import fetch
from converter.errors import DataError, FormatError
from converter.io.amira import read_landmarks
from converter.io.ansys import read_ansys_mesh
from converter.io.volume import VolumeMesh, reoriented, signed_volumes
from converter.template.embed import embedded_points, locate_points
from converter.template.model import (
    Anchor,
    Attachment,
    EmbeddedPoint,
    ExciterGroup,
    Material,
    Muscle,
    NodePoint,
    PeckLaw,
    Provenance,
    SoftPart,
    Template,
    WorldPoint,
)

PART = "soft_palate"
MESH_NODE = "palate/geometry/softPalate_adjustV1.node"
MESH_ELEM = "palate/geometry/softPalate_adjustV1.elem"
LANDMARK_DIR = "palate/landmarks_v4"
MM = 1e-3
SNAP_TOL = 4.0e-3
"""Landmarks outside the FEM but within this distance (m) of it are projected onto its surface."""

HARD_PALATE_X_MAX = 96.5e-3
HARD_PALATE_Z_MIN = 121.0e-3
SKULL_BASE_Z_MIN = 150.0e-3

# Thesis Table A.4: abbreviation -> (full name, landmark file stem, Fmax N, rest length l0 m).
TABLE_A4: dict[str, tuple[str, str, float, float]] = {
    "LVP": ("levator veli palatini", "levator-veli-palitini", 10.8, 4.20e-2),
    "MU": ("musculus uvulae", "musculus-uvulae", 5.56, 3.31e-2),
    "PGA": ("palatoglossus anterior", "palatoglossus", 3.22, 5.60e-2),
    "PGP": ("palatoglossus posterior", "palatoglossus", 3.22, 5.24e-2),
    "PP": ("palatopharyngeus", "palatopharyngeus", 12.8, 10.05e-2),
    "TVP": ("tensor veli palatini", "tensor-veli-palitini", 4.71, 3.66e-2),
}
TABLE_A4_LAW = dict(opt_ratio=1.00, max_ratio=2.00, tendon_ratio=0.0, passive_fraction=0.5, damping=0.0)

THESIS_MATERIAL = Material(
    kind="linear",
    density=1040.0,
    young=500.0,
    poisson=0.4995,
    incompressible=False,
    source="Tang 2017 Table 2.2 (soft palate: linear, E = 500 Pa, nu = 0.4995, rho = 1040 kg/m^3)",
)
ARTISYNTH_MATERIAL = Material(
    kind="linear",
    density=1040.0,
    young=15000.0,
    poisson=0.49,
    rayleigh_alpha=1.0,
    rayleigh_beta=0.03,
    incompressible=False,
    source="ArtiSynth palate/SoftPalateModel, palateV2: linear E = 15 kPa, nu = 0.49, "
    "particle damping 1.0, stiffness damping 0.03",
)

# ---------------------------------------------------------------------------------------------
# Bundle files (the Amira landmarks and the ANSYS mesh are read by converter.io)


def read_bundle(path: str | Path) -> NDArray[np.int64]:
    """Palate ``.bundle``: (S, 2) 0-based landmark index pairs, one fibre segment each."""
    vals = Path(path).read_text(encoding="utf-8").split()
    if len(vals) % 2:
        raise FormatError(path, "odd number of indices")
    return np.asarray(vals, np.int64).reshape(-1, 2)


def segment_chains(pairs: NDArray[np.int64]) -> list[list[int]]:
    """Split segment pairs (in file order) into polylines: a pair continues the current chain when
    its first index is the chain's last point."""
    chains: list[list[int]] = []
    for a, b in pairs.tolist():
        if chains and chains[-1][-1] == a:
            chains[-1].append(b)
        else:
            chains.append([a, b])
    return chains


# ---------------------------------------------------------------------------------------------
# Mesh


def load_mesh() -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """adjustV1 nodes (m) and oriented tets; also the flipped and degenerate tet indices.

    Tets with negative signed volume are flipped (nodes 1 <-> 2, as ArtiSynth's readers do) by
    :func:`converter.io.volume.reoriented`; degenerate tets (|volume| <= 1e-9 of the mean volume)
    are reported and kept as stored.
    """
    mesh = read_ansys_mesh(fetch(MESH_NODE), fetch(MESH_ELEM))
    if set(mesh.cells) != {"tet"}:
        raise DataError(f"{MESH_ELEM}: expected only tetrahedra, found {mesh.counts()}")
    mesh = VolumeMesh(nodes=mesh.nodes * MM, cells=mesh.cells, cell_ids=mesh.cell_ids, node_ids=mesh.node_ids,
                      source=mesh.source)
    vol = signed_volumes(mesh)["tet"]
    flat = np.where(np.abs(vol) <= 1e-9 * np.abs(vol).mean())[0]
    oriented, flipped = reoriented(mesh)
    return mesh.nodes, oriented.cells["tet"], np.flatnonzero(flipped["tet"]), flat


# ---------------------------------------------------------------------------------------------
# Muscles


def _landmark_set(stem: str, side: str) -> tuple[NDArray[np.float64], list[list[int]], str, str]:
    lm = f"{LANDMARK_DIR}/LM_{stem}_{side}.landmarkAscii"
    bd = f"{LANDMARK_DIR}/LM_{stem}_{side}.bundle"
    # the palatopharyngeus files declare more markers than they hold (converter.io.amira)
    sets = read_landmarks(fetch(lm), check_count=stem != "palatopharyngeus")
    if len(sets) != 1:
        raise DataError(f"{lm}: expected one landmark set, found {len(sets)}")
    pts = sets[0] * MM
    pairs = read_bundle(fetch(bd))
    if pairs.max() >= len(pts):
        raise DataError(f"{bd} refers to landmark {pairs.max()} of {len(pts)}")
    return pts, segment_chains(pairs), lm, bd


def _pharyngeal_anchor() -> NDArray[np.float64]:
    """Pharyngeal-wall end of the palatopharyngeus (m): the left landmark file's point that no
    bundle segment uses; the right anchor is its mirror (the right file lacks it)."""
    pts, chains, lm, _ = _landmark_set("palatopharyngeus", "L")
    used = {i for c in chains for i in c}
    extra = [i for i in range(len(pts)) if i not in used]
    if len(extra) != 1:
        raise DataError(f"{lm}: expected one landmark outside the bundle (the pharyngeal anchor), found {len(extra)}")
    return pts[extra[0]]


def _muscle_polylines(abbr: str, side: str) -> tuple[list[NDArray[np.float64]], list[str], tuple[str, ...]]:
    """Fascicle polylines (m) of a Table A.4 muscle and the role of each fascicle's special points.

    Roles are per fascicle: "world_end" (last point fixed in space), "tongue_start" (first point
    re-bound to an FEM node attached to the tongue) or "".
    """
    stem = TABLE_A4[abbr][1]
    pts, chains, lm, bd = _landmark_set(stem, side)
    lines = [pts[c] for c in chains]
    roles = [""] * len(lines)
    sources: tuple[str, ...] = (lm, bd)
    if abbr in ("PGA", "PGP"):
        if len(lines) != 2:
            raise DataError(f"{bd}: palatoglossus should have 2 strands, has {len(lines)}")
        # orient each strand inferior -> superior; the inferior end lies by the tongue
        lines = [ln if ln[0, 2] <= ln[-1, 2] else ln[::-1] for ln in lines]
        order = np.argsort([ln[:, 0].mean() for ln in lines])  # anterior = smaller mean x
        lines = [lines[order[0 if abbr == "PGA" else 1]]]
        roles = ["tongue_start"]
    elif abbr == "PP":
        anchor = _pharyngeal_anchor() * np.array([1.0, 1.0 if side == "L" else -1.0, 1.0])
        lines = [ln if ln[0, 2] >= ln[-1, 2] else ln[::-1] for ln in lines]  # superior -> inferior
        lines = [np.vstack([ln, anchor]) for ln in lines]
        roles = ["world_end"] * len(lines)
        sources += (f"{LANDMARK_DIR}/LM_palatopharyngeus_L.landmarkAscii",)
    elif abbr == "TVP":
        ends = {c[-1] for c in chains}
        if len(ends) != 1:
            raise DataError(f"{bd}: tensor strands should converge on one point (the hamulus)")
        roles = ["world_end"] * len(lines)
    return lines, roles, tuple(dict.fromkeys(sources))


def _anchors_for_points(
    pts: NDArray[np.float64], nodes: NDArray[np.float64], tets: NDArray[np.int64]
) -> tuple[list[EmbeddedPoint], NDArray[np.float64]]:
    loc = locate_points(nodes, {"tet": tets}, pts)
    far = loc.distance > SNAP_TOL
    if far.any():
        raise DataError(
            f"{int(far.sum())} soft-palate muscle landmark(s) lie {loc.distance[far].max() * 1e3:.1f} mm "
            f"outside the FEM (snap tolerance {SNAP_TOL * 1e3:.1f} mm)"
        )
    return embedded_points(PART, {"tet": tets}, loc), loc.distance


def build_muscles(
    nodes: NDArray[np.float64], tets: NDArray[np.int64]
) -> tuple[dict[str, Muscle], dict[str, NDArray[np.float64]], NDArray[np.int64]]:
    """All Table A.4 muscles (both sides) on the given mesh.

    Returns (muscles by name, snap distance (m) per muscle point of each muscle, tongue-bound node
    indices in the order L-PGA, L-PGP, R-PGA, R-PGP).
    """
    muscles: dict[str, Muscle] = {}
    snaps: dict[str, NDArray[np.float64]] = {}
    tongue_nodes: list[int] = []
    for side, side_name in (("L", "left"), ("R", "right")):
        for abbr, (full, _stem, fmax, _l0) in TABLE_A4.items():
            lines, roles, sources = _muscle_polylines(abbr, side)
            fascicles: list[list[Anchor]] = []
            snap: list[float] = []
            for line, role in zip(lines, roles):
                inner = line[:-1] if role == "world_end" else line[1:] if role == "tongue_start" else line
                anchors, dist = _anchors_for_points(inner, nodes, tets)
                chain: list[Anchor] = list(anchors)
                snap.extend(dist.tolist())
                if role == "world_end":
                    chain.append(WorldPoint(position=line[-1].copy()))
                if role == "tongue_start":
                    dn = np.linalg.norm(nodes - line[0], axis=1)
                    dn[[n for n in tongue_nodes]] = np.inf  # one FEM node per strand end
                    node = int(np.argmin(dn))
                    chain.insert(0, NodePoint(part=PART, node=node))
                    tongue_nodes.append(node)
                fascicles.append(chain)
            lengths = [float(np.linalg.norm(np.diff(_rest_positions(f, nodes), axis=0), axis=1).sum()) for f in fascicles]
            rest = float(np.mean(lengths))
            law = PeckLaw(
                opt_length=TABLE_A4_LAW["opt_ratio"] * rest,
                max_length=TABLE_A4_LAW["max_ratio"] * rest,
                tendon_ratio=TABLE_A4_LAW["tendon_ratio"],
                passive_fraction=TABLE_A4_LAW["passive_fraction"],
                damping=TABLE_A4_LAW["damping"],
            )
            name = f"{abbr}_{side}"
            muscles[name] = Muscle(
                name=name,
                structure="soft_palate",
                side=side_name,  # type: ignore[arg-type]
                fascicles=fascicles,
                segment_fmax=[np.full(len(f) - 1, fmax / len(fascicles)) for f in fascicles],
                fmax=fmax,
                law=law,
                full_name=full,
                provenance=Provenance(
                    sources=sources,
                    source_units="mm",
                    transform="scale 0.001 (mm -> m)",
                    notes=f"Table A.4 Fmax {fmax} N per side, shared by {len(fascicles)} parallel fascicle(s); "
                    f"Lopt/Lmax from the mean fascicle rest length {rest * 1e3:.1f} mm "
                    f"(thesis l0 {TABLE_A4[abbr][3] * 1e3:.1f} mm)",
                ),
            )
            snaps[name] = np.asarray(snap)
    return muscles, snaps, np.asarray(tongue_nodes, np.int64)


def _rest_positions(chain: list[Anchor], nodes: NDArray[np.float64]) -> NDArray[np.float64]:
    out = []
    for a in chain:
        if isinstance(a, EmbeddedPoint):
            out.append(a.rest)
        elif isinstance(a, NodePoint):
            out.append(nodes[a.node])
        elif isinstance(a, WorldPoint):
            out.append(a.position)
        else:
            raise TypeError(f"unexpected anchor {type(a).__name__} in the soft palate")
    return np.asarray(out)


def anchor_rest_positions(chain: list[Anchor], part: SoftPart) -> NDArray[np.float64]:
    """World rest positions (m) of a soft-palate fascicle's anchors."""
    return _rest_positions(chain, part.nodes)


# ---------------------------------------------------------------------------------------------
# Template fragment


def build_soft_palate(material: str = "thesis", maxilla_pose: NDArray[np.float64] | None = None) -> Template:
    """Build the soft-palate fragment: part ``soft_palate``, its 12 muscles, attachments, exciters.

    Args:
        material: "thesis" (Table 2.2, E = 500 Pa, nu = 0.4995) or "artisynth" (E = 15 kPa, nu = 0.49).
        maxilla_pose: 4x4 body-local -> world pose of the maxilla at rest (default identity, the
            template's maxilla pose); the hard-palate nodes' ``local`` coordinates use its inverse.

    Returns:
        A :class:`Template` named "soft_palate" (SI units, Badin frame).
    """
    if material not in ("thesis", "artisynth"):
        raise ValueError(f"material must be 'thesis' or 'artisynth', not {material!r}")
    nodes, tets, flipped, flat = load_mesh()
    mat = THESIS_MATERIAL if material == "thesis" else ARTISYNTH_MATERIAL
    muscles, _snaps, tongue_nodes = build_muscles(nodes, tets)

    hard = np.where((nodes[:, 0] < HARD_PALATE_X_MAX) & (nodes[:, 2] > HARD_PALATE_Z_MIN))[0]
    skull = np.where(nodes[:, 2] > SKULL_BASE_Z_MIN)[0]
    skull = np.setdiff1d(skull, hard)
    pose = np.eye(4) if maxilla_pose is None else np.asarray(maxilla_pose, float)
    inv = np.linalg.inv(pose)
    local = nodes[hard] @ inv[:3, :3].T + inv[:3, 3]

    handling = (
        f"{len(flipped)} tets with negative volume are folded (their faces are combinatorially consistent "
        "with their neighbours, i.e. the geometry, not the node order, is inverted); as ArtiSynth's reader "
        "does, their node order was flipped (nodes 1<->2) so every element has positive volume; they stay "
        f"listed in element_sets['folded_source']. {len(flat)} tet(s) with zero volume kept as is, listed in "
        "element_sets['degenerate_source']."
    )
    part = SoftPart(
        name=PART,
        nodes=nodes,
        cells={"tet": tets},
        material=mat,
        provenance=Provenance(
            sources=(MESH_NODE, MESH_ELEM),
            source_units="mm",
            transform="scale 0.001 (mm -> m); Badin frame as stored",
            notes="ArtiSynth palate/SoftPalateModel lineage (landmarks_v4); see converter.template.palate",
        ),
        node_sets={"hard_palate": hard, "skull_base": skull, "tongue": np.unique(tongue_nodes)},
        element_sets={"folded_source": ("tet", flipped), "degenerate_source": ("tet", flat)},
        inverted_handling=handling,
    )
    attachments = {
        "soft_palate_maxilla": Attachment(
            name="soft_palate_maxilla", part=PART, nodes=hard, target="maxilla", kind="rigid", local=local,
            source="nodes with x < 96.5 mm and z > 121 mm (hard-palate edge; SoftPalateModel.anchorPalate)",
        ),
        "soft_palate_skull_base": Attachment(
            name="soft_palate_skull_base", part=PART, nodes=skull, target="world", kind="fixed",
            source="nodes with z > 150 mm (levator origin at the skull base; SoftPalateModel.anchorPalate)",
        ),
        "soft_palate_tongue": Attachment(
            name="soft_palate_tongue", part=PART, nodes=np.unique(tongue_nodes), target="tongue", kind="embedded",
            embedding=None,
            source="FEM nodes nearest to the inferior ends of the palatoglossus strands; deferred: "
            "embed in the tongue FEM at assembly (resolve_tongue_attachment)",
        ),
    }
    exciters = {
        abbr: ExciterGroup(name=abbr, targets=[f"{abbr}_L", f"{abbr}_R"], gains=[1.0, 1.0], structure="soft_palate")
        for abbr in TABLE_A4
    }
    return Template(
        name="soft_palate",
        soft={PART: part},
        muscles=muscles,
        exciters=exciters,
        attachments=attachments,
        notes=[
            "soft palate: adjustV1 mesh + landmarks_v4 muscles (palateV2 polylines are Java-only)",
            f"soft palate material: {mat.source}",
        ],
    )


def resolve_tongue_attachment(template: Template, tongue: str = "tongue") -> None:
    """Fill the deferred ``soft_palate_tongue`` attachment with embeddings in the tongue FEM.

    Each attached soft-palate node is embedded in the tongue element containing it, or at the
    nearest point of the tongue's boundary. No-op when the template has no tongue soft part.
    """
    att = template.attachments.get("soft_palate_tongue")
    if att is None or tongue not in template.soft:
        return
    t = template.soft[tongue]
    pts = template.soft[att.part].nodes[att.nodes]
    loc = locate_points(t.nodes, t.cells, pts)
    att.embedding = embedded_points(tongue, t.cells, loc)
    att.target = tongue
