"""The tongue FEM of the template (Buchaillard et al. 2009, as rebuilt in ArtiSynth's HexTongueDemo).

946 nodes (``tongue3d/geometry/tongue.node``, m) plus two fixed styloid points, 740 hexahedra
(``tongue.elem``, ANSYS node order). The rest (reference) configuration is ArtiSynth's
``tongue_rest_il01.txt`` (948 rows, mm), which matches the jaw at its rest pose when the jaw frame is
at the COM of ``ubcjaw_symmetric.obj`` (see :mod:`converter.template.jaw_hyoid`).

Muscles are ArtiSynth's default line-muscle variant: 21 bundles from ``CreateMuscles.mac`` (elements)
and ``Fibers.mac`` (fascicles as node chains); every consecutive node pair of a fascicle is a
constant-force fibre segment (F = Fmax a) whose Fmax is the bundle force of ``MuscleMaxForce.txt``
distributed by element volume (``HexTongueDemo.setVolumeDepMaxForce``). The transverse and vertical
bundles are split into anterior/middle/posterior sub-bundles by the element sets of the ArtiSynth
exciter files ``tongue3d/exciters/{TRANS,VERT}{a,m,p}.art``, giving the groups of thesis Table A.3.

Inverted corners: in the rest posture two hexahedra (0-based 34 and 404, a mirror pair) have one
slightly negative corner Jacobian (JR about -0.12 %). The template keeps the source geometry
unchanged (it is what ArtiSynth simulates); simulation meshes must use a conforming tet split in
which every tet is positive (the MJCF writer checks this), and the report lists these elements.
"""

from __future__ import annotations

import numpy as np

from converter.data import fetch
from converter.errors import FormatError
from converter.io.ansys import read_ansys_mesh
from converter.io.apdl import read_fibers, read_muscle_elements
from converter.io.art import read_art_exciter
from converter.io.attach import read_index_list
from converter.io.points import read_points
from converter.quality import element_volumes
from converter.template.model import (
    Attachment,
    ExciterGroup,
    Material,
    Muscle,
    NodePoint,
    Provenance,
    SoftPart,
    Template,
)

NODES = "tongue3d/geometry/tongue.node"
ELEMS = "tongue3d/geometry/tongue.elem"
REST = "jawTongue/geometry/tongue_rest_il01.txt"
JAW_ATTACH = "jawTongue/geometry/jawAttachmentsStephanie.txt"
HYOID_ATTACH = "jawTongue/geometry/hyoidAttachmentsPartial.txt"
MUSCLES_MAC = "tongue3d/geometry/CreateMuscles.mac"
FIBERS_MAC = "tongue3d/geometry/Fibers.mac"
MAX_FORCE = "tongue3d/geometry/MuscleMaxForce.txt"
EXCITER_DIR = "tongue3d/exciters/"

SHIFT = np.array([0.002, 0.0, 0.0])  # BadinJawHyoidTongue moves the tongue 2 mm back ("tongueBackward")
STYLOID = (946, 947)  # 946 right (+y), 947 left (-y)
FIBRE_ID_MAP = {4037: 947, 4042: 946}  # Fibers.mac ids of the styloid points

MATERIAL = Material(
    kind="mooney_rivlin", density=1040.0, c10=1037.0, c20=486.0, bulk_modulus=10 * 1037.0,
    rayleigh_alpha=40.0, rayleigh_beta=0.03, incompressible=True,
    source="Buchaillard et al. 2009 (thesis Table 2.2); ArtiSynth HexTongueDemo.setTongueProperties",
)

SPLIT_BUNDLES = {"TRANS": ("A", "M", "P"), "VERT": ("A", "M", "P")}


def _read_max_forces(path) -> dict[str, float]:
    out: dict[str, float] = {}
    for lineno, line in enumerate(open(path, encoding="utf-8"), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2:
            raise FormatError(path, f"expected 'NAME force', got {line.strip()!r}", lineno)
        try:
            out[parts[0]] = float(parts[1])
        except ValueError:
            raise FormatError(path, f"non-numeric force {parts[1]!r}", lineno) from None
    return out


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, float]:
    """Best rigid 4x4 mapping ``src`` to ``dst`` (least squares) and its max residual (m)."""
    cs, cd = src.mean(0), dst.mean(0)
    U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    res = float(np.linalg.norm(src @ R.T + T[:3, 3] - dst, axis=1).max())
    return T, res


def segment_max_forces(fascicles: list[np.ndarray], elems: np.ndarray, hexes: np.ndarray,
                       volumes: np.ndarray, bundle_force: float) -> list[np.ndarray]:
    """Distribute a bundle's max force over its fibre segments by element volume.

    For segment (n0, n1): V = volume of the bundle's elements containing both nodes, else the mean
    volume of the bundle's elements containing n0 (else n1). Raw force F V; all raw forces are then
    scaled so that the sum over fascicles of each fascicle's largest segment force equals F.
    """
    conn = hexes[elems]
    raw: list[np.ndarray] = []
    for chain in fascicles:
        vals = []
        for n0, n1 in zip(chain[:-1], chain[1:]):
            has0 = (conn == n0).any(1)
            has1 = (conn == n1).any(1)
            both = has0 & has1
            if both.any():
                v = volumes[elems[both]].sum()
            elif has0.any():
                v = volumes[elems[has0]].mean()
            elif has1.any():
                v = volumes[elems[has1]].mean()
            else:
                v = volumes[elems].mean()
            vals.append(bundle_force * v)
        raw.append(np.array(vals))
    scale = bundle_force / sum(r.max() for r in raw)
    return [r * scale for r in raw]


def _segment_subgroup(chain: np.ndarray, elems: np.ndarray, hexes: np.ndarray,
                      sets: dict[str, set[int]]) -> str:
    """Sub-bundle (A/M/P) of a fascicle: the set holding most of its segments' elements."""
    votes = dict.fromkeys(sets, 0)
    conn = hexes[elems]
    for n0, n1 in zip(chain[:-1], chain[1:]):
        both = elems[((conn == n0).any(1)) & ((conn == n1).any(1))]
        for key, s in sets.items():
            votes[key] += sum(int(e) in s for e in both)
    return max(votes, key=lambda k: (votes[k], k == "M"))


def build_tongue(jaw_rest_pose: np.ndarray) -> tuple[Template, np.ndarray]:
    """The tongue fragment: soft part, 25 muscles, exciters, jaw/hyoid/styloid attachments.

    Returns the fragment and the hyoid rest pose implied by the rest posture (4x4, body-local ->
    world; a 0.66 deg rotation about +y of the loaded hyoid in the library's data).
    """
    mesh = read_ansys_mesh(fetch(NODES), fetch(ELEMS))
    if set(mesh.cells) != {"hex"} or len(mesh.cells["hex"]) != 740 or len(mesh.nodes) != 946:
        raise FormatError(fetch(NODES), "expected 946 nodes and 740 hexahedra for the tongue")
    hexes = mesh.cells["hex"]
    rest = read_points(fetch(REST), expected_rows=948) * 1e-3  # mm -> m
    loaded = mesh.nodes + SHIFT
    jaw_nodes = read_index_list(fetch(JAW_ATTACH)).astype(int)  # 0-based (notes §8)
    hyoid_nodes = read_index_list(fetch(HYOID_ATTACH)).astype(int)
    jaw_res = float(np.linalg.norm(loaded[jaw_nodes] @ jaw_rest_pose[:3, :3].T + jaw_rest_pose[:3, 3]
                                   - rest[jaw_nodes], axis=1).max())
    T_hyoid, hyoid_res = kabsch(loaded[hyoid_nodes], rest[hyoid_nodes])

    volumes = element_volumes(mesh.nodes, hexes, "hex")  # at tongue.node, as ArtiSynth builds forces
    part = SoftPart(
        name="tongue", nodes=rest, cells={"hex": hexes}, material=MATERIAL,
        provenance=Provenance(
            (NODES, ELEMS, REST), "m (nodes), mm (rest posture)",
            transform="reference = tongue_rest_il01.txt x 1e-3; tongue.node + (0.002, 0, 0) m gives the loaded pose",
            notes=f"jaw-attached nodes match the jaw rest pose to {jaw_res * 1e3:.4f} mm; "
                  f"hyoid-attached nodes fit a rigid hyoid pose to {hyoid_res * 1e3:.4f} mm",
        ),
        node_sets={"styloid": np.array(STYLOID), "jaw_attached": jaw_nodes, "hyoid_attached": hyoid_nodes},
        inverted_handling="kept as in the source; the 6-tet simulation split is all-positive",
        configurations={"tongue.node": np.vstack([loaded, rest[list(STYLOID)]])},
    )
    attachments = {
        "tongue_jaw": Attachment("tongue_jaw", "tongue", jaw_nodes, "jaw", "rigid", local=loaded[jaw_nodes], source=JAW_ATTACH),
        "tongue_hyoid": Attachment("tongue_hyoid", "tongue", hyoid_nodes, "hyoid", "rigid", local=loaded[hyoid_nodes], source=HYOID_ATTACH),
        "tongue_styloid": Attachment("tongue_styloid", "tongue", np.array(STYLOID), "world", "fixed", local=rest[list(STYLOID)], source=REST),
    }
    muscles, exciters = build_tongue_muscles(hexes, volumes, part.element_sets)
    frag = Template(name="tongue", soft={"tongue": part}, muscles=muscles, exciters=exciters, attachments=attachments)
    return frag, T_hyoid


def build_tongue_muscles(hexes: np.ndarray, volumes: np.ndarray,
                         element_sets: dict[str, tuple[str, np.ndarray]]) -> tuple[dict[str, Muscle], dict[str, ExciterGroup]]:
    """Tongue muscles (21 bundles, TRANS and VERT split into A/M/P) and their exciter groups."""
    bundle_elems = read_muscle_elements(fetch(MUSCLES_MAC))
    names = list(bundle_elems)
    fibres = read_fibers(fetch(FIBERS_MAC), names, id_map=FIBRE_ID_MAP)
    forces = _read_max_forces(fetch(MAX_FORCE))
    art = {f.name: f for f in (read_art_exciter(fetch(EXCITER_DIR + f"{b}{s.lower()}.art"))
                               for b, subs in SPLIT_BUNDLES.items() for s in subs)}
    muscles: dict[str, Muscle] = {}
    for k, name in enumerate(names):
        base, _, suffix = name.partition("_")
        side = {"L": "left", "R": "right"}.get(suffix, "mid")
        elems = np.asarray(bundle_elems[name], dtype=int)
        fbundle = forces[base] / (2.0 if suffix else 1.0)
        chains = [np.asarray(c, dtype=int) for c in fibres[name]]
        seg = segment_max_forces(chains, elems, hexes, volumes, fbundle)
        element_sets[name] = ("hex", elems)
        src = Provenance((MUSCLES_MAC, FIBERS_MAC, MAX_FORCE), "node/element ids")
        if base not in SPLIT_BUNDLES:
            muscles[name] = Muscle(name, "tongue", side, [[NodePoint("tongue", int(n)) for n in c] for c in chains],
                                   seg, fbundle, law=None, elements=("hex", elems), provenance=src)
            continue
        sets = {s: {int(elems[t.index]) for t in art[f"{base}{s.lower()}"].targets if t.bundle == k}
                for s in SPLIT_BUNDLES[base]}
        groups = [_segment_subgroup(c, elems, hexes, sets) for c in chains]
        for s in SPLIT_BUNDLES[base]:
            idx = [i for i, g in enumerate(groups) if g == s]
            sub = f"{base}{s}_{suffix}"
            sub_elems = np.array(sorted(sets[s]), dtype=int)
            element_sets[sub] = ("hex", sub_elems)
            muscles[sub] = Muscle(sub, "tongue", side, [[NodePoint("tongue", int(n)) for n in chains[i]] for i in idx],
                                  [seg[i] for i in idx], float(sum(seg[i].max() for i in idx)), law=None,
                                  elements=("hex", sub_elems), provenance=src)
    return muscles, tongue_exciters(muscles)


def tongue_exciters(muscles: dict[str, Muscle]) -> dict[str, ExciterGroup]:
    """Bilateral groups (``GGP`` -> GGP_L + GGP_R, ``TRANS`` -> all six TRANS sub-bundles, ...) plus
    one group per side for each split bundle (``TRANS_L``)."""
    out: dict[str, ExciterGroup] = {}
    by_base: dict[str, list[str]] = {}
    for name in muscles:
        base = name.split("_")[0]
        by_base.setdefault(base, []).append(name)
    for base, members in by_base.items():
        if base not in muscles:  # SL is both a muscle and its own exciter target
            out[base] = ExciterGroup(base, members, [1.0] * len(members), "tongue")
    for whole, subs in SPLIT_BUNDLES.items():
        for suffix in ("L", "R"):
            members = [f"{whole}{s}_{suffix}" for s in subs]
            out[f"{whole}_{suffix}"] = ExciterGroup(f"{whole}_{suffix}", members, [1.0] * 3, "tongue")
        out[whole] = ExciterGroup(whole, [f"{whole}_L", f"{whole}_R"], [1.0, 1.0], "tongue")
    return out
