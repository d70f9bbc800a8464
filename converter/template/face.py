"""The face of the FRANK template: three-layer hex/wedge FEM, eleven muscles, jaw/skull attachments.

Source (all metres, Badin frame, used as stored): ``face/geometry/badinface_oop_csa_midsagittal``
(ANSYS; 8720 nodes, 6024 hexes + 318 wedges = ANSYS degenerate hexes with K = L, O = P), the muscle
markers ``face_muscles_CH_with_LLS.node`` and fibre topology ``face_muscles_topology_flynn.mac``
(the ArtiSynth ``BadinFaceDemo`` configuration), and the attachment lists of ``face/geometry``.

Element orientation: every hex is stored with mirrored winding (negative Jacobian at all eight
corners). As ArtiSynth's reader does, hexes are re-ordered to (L, K, J, I, P, O, N, M) -- the same
element with reversed face winding -- which makes all of them positive. The wedges (I, J, K, M, N, O)
are positive as stored.

Layers: not identified. The ANSYS attributes carry no layer information, and the through-thickness
edges cannot be read off the node order (about 100 hexes are rotated, so I-M is not always the
thickness direction); ``node_sets`` / ``element_sets`` are left empty.

Muscles (thesis Table A.2; ``BadinFaceDemo`` / ``AnsysFaceMuscleFiberReader``): the macro lists 12
muscles; MAS (masseter) is dropped (its markers are absent from the node file, and ArtiSynth deletes
it). Each fibre is a polyline of markers; segments whose markers are missing are skipped. Only the
left-side markers (y <= 1e-4 m) are used; the right side is the left side mirrored about y = 0
(mid-sagittal markers are shared), as ArtiSynth does. One :class:`Muscle` per side (``DAO_L``,
``DAO_R``, ...) and one bilateral exciter per muscle. Constant-force fibres (``law=None``): Fmax
1 N per segment (Table A.2; ArtiSynth sets max force 1 N, Lopt = rest length, Lmax = 2 rest length
per segment). Marker points become :class:`EmbeddedPoint`s with trilinear (hex) / wedge shape
function weights of the containing element; a marker outside the FEM is projected onto the nearest
boundary point (ArtiSynth's ``findNearestSurfaceElement``).

Attachments (``BadinFaceDemo``, origModel = false):

* ``face_jaw``: ``face_jaw_attachments.txt`` (0-based node list indices; 329 deep-surface nodes),
  welded to the jaw (kind "rigid"). ``local`` = the node's coordinates in the jaw's body frame at the
  pose the face was built against. That pose is the jaw's *loaded* (OBJ) pose: the nodes lie at a
  median 0.6 mm from ``ubcjaw_symmetric.obj`` as loaded, 0.8 mm after the template's rest rotation
  and 2.9 mm at the intercuspal pose, so by default local = world (``jaw_pose`` overrides it).
* ``face_edge``, ``face_nose``, ``face_zygomatic``: ``edge_nodes.nodenum``,
  ``nose_nodes_to_fix.txt``, ``zygomatic_ligament_attachments.txt`` (ANSYS node numbers), fixed in
  space (ArtiSynth makes them non-dynamic, i.e. welded to the static skull). A node listed both for
  the jaw and as fixed keeps the jaw attachment.

Material (thesis Table 2.2; ``BadinFaceDemo.setFaceProperties``): Mooney-Rivlin C10 = 2500 Pa,
C20 = 1175 Pa, bulk modulus 10 C10, density 1040 kg/m^3, incompressible, Rayleigh alpha 19 1/s,
beta 0.055 s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from converter.data import fetch
from converter.errors import DataError
from converter.io.ansys import read_ansys_mesh, read_ansys_nodes
from converter.io.apdl import read_face_muscles
from converter.io.attach import read_index_list
from converter.io.volume import reoriented
from converter.template.embed import embedded_points, locate_points
from converter.template.model import (
    Anchor,
    Attachment,
    EmbeddedPoint,
    ExciterGroup,
    Material,
    Muscle,
    Provenance,
    SoftPart,
    Template,
)

PART = "face"
GEOM = "face/geometry/"
MESH_NODE = GEOM + "badinface_oop_csa_midsagittal.node"
MESH_ELEM = GEOM + "badinface_oop_csa_midsagittal.elem"
MUSCLE_NODES = GEOM + "face_muscles_CH_with_LLS.node"
MUSCLE_MACRO = GEOM + "face_muscles_topology_flynn.mac"
JAW_ATTACH = GEOM + "face_jaw_attachments.txt"
FIXED_LISTS = {
    "face_edge": GEOM + "edge_nodes.nodenum",
    "face_nose": GEOM + "nose_nodes_to_fix.txt",
    "face_zygomatic": GEOM + "zygomatic_ligament_attachments.txt",
}
MIDSAGITTAL_TOL = 1e-4
"""|y| (m) below which a marker is mid-sagittal (ArtiSynth ``BadinFaceDemo.midsagittalTol``)."""

# Thesis Table A.2: abbreviation -> (full name, Fmax N, l0 m)
TABLE_A2: dict[str, tuple[str, float, float]] = {
    "DAO": ("depressor anguli oris", 1.0, 2.69e-2),
    "BUC": ("buccinator", 1.0, 3.74e-2),
    "DLI": ("depressor labii inferioris", 1.0, 1.85e-2),
    "MENT": ("mentalis", 1.0, 1.62e-2),
    "OOM": ("orbicularis oris marginalis (middle)", 1.0, 7.44e-2),
    "OOP": ("orbicularis oris peripheralis", 1.0, 8.51e-2),
    "LLSAN": ("levator labii superioris alaeque nasi", 1.0, 3.25e-2),
    "LAO": ("levator anguli oris", 1.0, 3.49e-2),
    "RIS": ("risorius", 1.0, 5.30e-2),
    "ZYG": ("zygomaticus", 1.0, 5.57e-2),
    "LLS": ("levator labii superioris", 1.0, 3.51e-2),
}

FACE_MATERIAL = Material(
    kind="mooney_rivlin",
    density=1040.0,
    c10=2500.0,
    c20=1175.0,
    c01=0.0,
    bulk_modulus=25000.0,
    rayleigh_alpha=19.0,
    rayleigh_beta=0.055,
    incompressible=True,
    source="Tang 2017 Table 2.2 (face: M.R. c10 = 2500, c20 = 1175 Pa, kappa = 10 c10, rho = 1040); "
    "damping from ArtiSynth BadinFaceDemo.setFaceProperties",
)

# ---------------------------------------------------------------------------------------------
# Mesh


def load_mesh() -> tuple[NDArray[np.float64], dict[str, NDArray[np.int64]]]:
    """Face nodes (m) and positive cells {"hex", "wedge"}.

    The hexes, all stored with mirrored winding, are re-ordered to (L K J I P O N M) by
    :func:`converter.io.volume.reoriented`; the wedges are positive as stored.

    Raises DataError when node ids are not 1..N, an element is neither a hex nor a wedge, or the
    stored orientation is not as described (every hex negative, every wedge positive).
    """
    mesh = read_ansys_mesh(fetch(MESH_NODE), fetch(MESH_ELEM))
    if not np.array_equal(mesh.node_ids, np.arange(1, len(mesh.node_ids) + 1)):
        raise DataError(f"{MESH_NODE}: node ids are not 1..{len(mesh.node_ids)}")
    if set(mesh.cells) != {"hex", "wedge"}:
        raise DataError(f"{MESH_ELEM}: expected hexes and wedges only, found {mesh.counts()}")
    oriented, flipped = reoriented(mesh)
    if not flipped["hex"].all() or flipped["wedge"].any():
        raise DataError(
            f"{MESH_ELEM}: expected every hex stored inverted and every wedge positive, found "
            f"{int(flipped['hex'].sum())} of {len(flipped['hex'])} hexes and "
            f"{int(flipped['wedge'].sum())} of {len(flipped['wedge'])} wedges inverted"
        )
    cells = {"hex": oriented.cells["hex"], "wedge": oriented.cells["wedge"]}  # hex first, as stored before (the first
    # cell type that holds a point on a shared face embeds it)
    return mesh.nodes, cells


# ---------------------------------------------------------------------------------------------
# Muscles


def read_markers() -> dict[int, NDArray[np.float64]]:
    """Face muscle markers: ANSYS id -> position (m)."""
    ids, xyz = read_ansys_nodes(fetch(MUSCLE_NODES))
    return {int(i): p for i, p in zip(ids, xyz)}


def left_fibres() -> list[tuple[str, list[list[int]]]]:
    """Muscles of the macro except MAS, fibres restricted to left/mid-sagittal marker ids that exist.

    A fibre is split where a marker is missing (ArtiSynth skips those segments).
    """
    markers = read_markers()
    out = []
    for name, fibres in read_face_muscles(fetch(MUSCLE_MACRO)).items():
        if name == "MAS":
            continue
        if name not in TABLE_A2:
            raise DataError(f"{MUSCLE_MACRO}: muscle {name} is not in thesis Table A.2")
        kept: list[list[int]] = []
        for f in fibres:
            run: list[int] = []
            for mid in f.tolist():
                if mid in markers and markers[mid][1] <= MIDSAGITTAL_TOL:
                    run.append(mid)
                    continue
                if len(run) >= 2:
                    kept.append(run)
                run = []
            if len(run) >= 2:
                kept.append(run)
        if not kept:
            raise DataError(f"{MUSCLE_MACRO}: muscle {name} has no usable fibre")
        out.append((name, kept))
    return out


def mirror_y(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Reflect points about the mid-sagittal plane y = 0."""
    return np.asarray(p, float) * np.array([1.0, -1.0, 1.0])


def build_muscles(
    nodes: NDArray[np.float64], cells: dict[str, NDArray[np.int64]]
) -> tuple[dict[str, Muscle], dict[str, NDArray[np.float64]]]:
    """Face muscles of both sides; also the marker projection distance (m) per muscle point."""
    markers = read_markers()
    fibre_sets = left_fibres()
    # embed every distinct point once: left markers, then mirrored right ones
    left_ids = sorted({i for _, fs in fibre_sets for f in fs for i in f})
    left_pts = np.array([markers[i] for i in left_ids])
    mid = np.abs(left_pts[:, 1]) <= MIDSAGITTAL_TOL
    right_pts = np.where(mid[:, None], left_pts, mirror_y(left_pts))
    loc = locate_points(nodes, cells, np.vstack([left_pts, right_pts]))
    emb = embedded_points(PART, cells, loc)
    n = len(left_ids)
    index = {mid_: k for k, mid_ in enumerate(left_ids)}
    muscles: dict[str, Muscle] = {}
    dists: dict[str, NDArray[np.float64]] = {}
    src = (MUSCLE_NODES, MUSCLE_MACRO, MESH_NODE, MESH_ELEM)
    for name, fibres in fibre_sets:
        full, fmax, l0 = TABLE_A2[name]
        for side, off, side_name in (("L", 0, "left"), ("R", n, "right")):
            fascicles: list[list[Anchor]] = [[emb[index[i] + off] for i in f] for f in fibres]
            mname = f"{name}_{side}"
            muscles[mname] = Muscle(
                name=mname,
                structure="face",
                side=side_name,  # type: ignore[arg-type]
                fascicles=fascicles,
                segment_fmax=[np.full(len(f) - 1, fmax) for f in fascicles],
                fmax=fmax,
                law=None,
                full_name=full,
                provenance=Provenance(
                    sources=src,
                    source_units="m",
                    transform="identity" if side == "L" else "mirror y -> -y of the left-side markers",
                    notes=f"constant-force fibres, Table A.2 Fmax {fmax} N per segment; thesis l0 {l0 * 100:.2f} cm",
                ),
            )
            dists[mname] = np.array([loc.distance[index[i] + off] for f in fibres for i in f])
    return muscles, dists


def fascicle_rest_points(fascicle: list[Anchor]) -> NDArray[np.float64]:
    """Rest positions (m) of a fascicle of embedded points."""
    if not all(isinstance(a, EmbeddedPoint) for a in fascicle):
        raise TypeError("face fascicles hold EmbeddedPoints only")
    return np.array([a.rest for a in fascicle])  # type: ignore[union-attr]


# ---------------------------------------------------------------------------------------------
# Template fragment


def build_face(jaw_pose: NDArray[np.float64] | None = None) -> Template:
    """Build the face fragment: part ``face``, 22 muscles (11 per side), attachments, 11 exciters.

    Args:
        jaw_pose: 4x4 body-local -> world pose of the jaw that the face's stored geometry matches
            (default identity: the jaw's loaded pose, see the module docstring). The jaw-attached
            nodes' ``local`` coordinates are ``inv(jaw_pose) @ node``.

    Returns:
        A :class:`Template` named "face" (SI, Badin frame).
    """
    nodes, cells = load_mesh()
    n = len(nodes)
    jaw_idx = read_index_list(fetch(JAW_ATTACH))
    if jaw_idx.min() < 0 or jaw_idx.max() >= n:
        raise DataError(f"{JAW_ATTACH}: 0-based indices outside 0..{n - 1}")
    jaw_idx = np.unique(jaw_idx)

    pose = np.eye(4) if jaw_pose is None else np.asarray(jaw_pose, float)
    inv = np.linalg.inv(pose)
    attachments = {
        "face_jaw": Attachment(
            name="face_jaw", part=PART, nodes=jaw_idx, target="jaw", kind="rigid",
            local=nodes[jaw_idx] @ inv[:3, :3].T + inv[:3, 3],
            source=f"{JAW_ATTACH} (0-based indices); local = jaw body frame at the pose the face was built against",
        )
    }
    taken = set(jaw_idx.tolist())
    overlaps: dict[str, int] = {}
    for name, path in FIXED_LISTS.items():
        ids = np.unique(read_index_list(fetch(path)))
        if ids.min() < 1 or ids.max() > n:
            raise DataError(f"{path}: ANSYS node numbers outside 1..{n}")
        idx = ids - 1
        keep = np.array([i not in taken for i in idx.tolist()], bool)
        overlaps[name] = int((~keep).sum())
        idx = idx[keep]
        taken.update(idx.tolist())
        attachments[name] = Attachment(
            name=name, part=PART, nodes=idx, target="world", kind="fixed",
            source=f"{path} (ANSYS node numbers); fixed in space as in BadinFaceDemo",
        )

    muscles, _ = build_muscles(nodes, cells)
    exciters = {
        abbr: ExciterGroup(name=abbr, targets=[f"{abbr}_L", f"{abbr}_R"], gains=[1.0, 1.0], structure="face")
        for abbr in TABLE_A2
    }
    part = SoftPart(
        name=PART,
        nodes=nodes,
        cells=cells,
        material=FACE_MATERIAL,
        provenance=Provenance(
            sources=(MESH_NODE, MESH_ELEM),
            source_units="m",
            transform="identity (Badin frame as stored); hex node order reversed (L K J I P O N M)",
        ),
        inverted_handling=(
            f"all {len(cells['hex'])} hexes are stored with mirrored winding (every corner Jacobian negative); "
            "re-ordered to (L K J I P O N M), which makes all of them positive; "
            f"the {len(cells['wedge'])} wedges are positive as stored. No element is genuinely inverted."
        ),
    )
    return Template(
        name="face",
        soft={PART: part},
        muscles=muscles,
        exciters=exciters,
        attachments=attachments,
        notes=[
            "face: badinface_oop_csa_midsagittal, muscles face_muscles_CH_with_LLS + topology_flynn (MAS dropped)",
            "face jaw attachment local coords at the jaw's loaded (OBJ) pose unless jaw_pose is given",
            "face fixed-list nodes also in the jaw list keep the jaw attachment: "
            + ", ".join(f"{k} {v}" for k, v in overlaps.items()),
        ],
    )
