"""Target orientation and the overlap of partial organs with their template parts (thesis §3.2.3).

**Orientation.** The correspondence search rejects pairs whose normals differ by more than 60°
(:mod:`converter.registration.correspondence`), so a subject surface must wind like the template
part it is registered to. Segmentations do not guarantee that: ``badinpalate.obj`` mixes both
windings, and the template airway's normals point into the lumen while a closed airway
segmentation (``airwayIan.obj``) points out of it - every true pair would be rejected and the
wrong wall matched. :func:`orient_like` makes each connected component of the subject surface
consistently wound, then flips it if most of its close pairs with the aligned template disagree.

**Overlap.** A *partial* organ covers a different extent than its template part: the Ian airway
is the pharyngeal tube from the nasopharynx to the trachea, the template airway the oral tract
from the lips to the larynx inlet with the velopharyngeal port closed; they share the oro- and
laryngopharynx only. Closest points found outside that overlap drag the template's oral airway
70 mm onto the pharynx (and the tongue with it). :func:`find_overlap` fixes, once, on the aligned
(not yet registered) geometry, which parts of each surface have a counterpart: a vertex is
covered when its closest point on the other surface is within ``distance`` (default
:data:`OVERLAP_MM`), not on that surface's open boundary, and the normals there agree within
``max_angle_deg``. Faces with all vertices covered form the overlap; patches smaller than
:data:`MIN_PATCH` of it are dropped. The registration then establishes correspondences between
the covered template surface and the covered subject surface only, and Table 3.5 reports the
distances over that fixed region (plus the distance of *every* subject vertex, so a misfit outside
the overlap stays visible).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from converter.registration.meshes import TriangleSurface
from converter.registration.proximity import TriangleMeshIndex, vertex_normals
from converter.subject.parts import compact

FloatArray = np.ndarray
IntArray = np.ndarray

OVERLAP_MM = 5.0
"""A vertex has a counterpart when the other surface is this close after the initial alignment (mm)."""

MAX_ANGLE_DEG = 60.0
"""Largest angle between the normals of a vertex and of its closest point (the correspondence rule)."""

MIN_PATCH = 0.02
"""Covered patches with fewer faces than this fraction of the overlap are dropped (speckle)."""

ORIENT_DISTANCE = 0.005
"""Pairs closer than this (m) vote on a subject component's orientation."""

ORIENT_VOTERS = 3000
"""At most this many vertices (evenly spread over the index) of a subject component vote."""


def face_components(n_vertices: int, faces: IntArray) -> IntArray:
    """Connected-component label (F,) of each face (faces sharing a vertex are connected)."""
    f = np.asarray(faces, np.int64)
    if not len(f):
        return np.zeros(0, np.int64)
    rows = np.repeat(np.arange(len(f)), 3)
    inc = sp.csr_matrix((np.ones(rows.size), (rows, f.ravel())), shape=(len(f), n_vertices))
    _, labels = connected_components(inc @ inc.T, directed=False)
    return labels


def orient_like(target: TriangleSurface, nodes: FloatArray, faces: IntArray) -> tuple[TriangleSurface, int, int]:
    """``target`` with every connected component consistently wound and turned to agree with the
    template surface (``nodes`` at their aligned positions, ``faces``); also the number of
    components that were flipped as a whole and the number of faces whose winding changed."""
    import trimesh

    v, f = target.vertices, np.array(target.faces)
    f0 = f.copy()
    labels = face_components(len(v), f)
    tv, tf = compact(nodes, faces)
    tmpl = TriangleMeshIndex(tv, tf, k=8)
    flipped = 0
    for c in np.unique(labels):
        sel = np.nonzero(labels == c)[0]
        sub = trimesh.Trimesh(v, f[sel], process=False)
        if not sub.is_winding_consistent:
            trimesh.repair.fix_winding(sub)
            f[sel] = sub.faces
        used = np.unique(f[sel])
        if len(used) > ORIENT_VOTERS:
            used = used[np.linspace(0, len(used) - 1, ORIENT_VOTERS).astype(np.int64)]
        cp = tmpl.query(v[used])
        vn = vertex_normals(v, f[sel])[used]
        close = (cp.distance < ORIENT_DISTANCE) & ~cp.on_boundary
        if close.sum() < 10:
            continue  # nothing of the template near this component: nothing to agree with
        dots = np.einsum("ij,ij->i", vn[close], cp.normal[close])
        if np.sum(dots < -0.5) > np.sum(dots > 0.5):
            f[sel] = f[sel][:, ::-1]
            flipped += 1
    changed = int(np.sum(np.any(f != f0, axis=1)))
    return TriangleSurface(v, f), flipped, changed


@dataclass(frozen=True)
class Overlap:
    """The part of a template surface and of a partial subject surface that correspond.

    ``template_faces`` (indices into the part's nodes) and ``subject_faces`` (into the target's
    vertices) are the covered faces; ``template_vertices`` / ``subject_vertices`` their vertex
    indices; ``template_fraction`` / ``subject_fraction`` the covered share of each surface's
    vertices; ``distance_mm`` the coverage distance used."""

    template_faces: IntArray
    subject_faces: IntArray
    template_vertices: IntArray
    subject_vertices: IntArray
    template_fraction: float
    subject_fraction: float
    distance_mm: float

    def target(self, full: TriangleSurface) -> TriangleSurface:
        """The covered subject surface (unreferenced vertices dropped)."""
        v, f = compact(full.vertices, self.subject_faces)
        return TriangleSurface(v, f)

    def summary(self) -> dict[str, float]:
        return {"template_fraction": round(self.template_fraction, 4), "subject_fraction": round(self.subject_fraction, 4),
                "distance_mm": self.distance_mm}


def _covered(points: FloatArray, normals: FloatArray, other: TriangleMeshIndex, distance: float, cos_min: float) -> np.ndarray:
    cp = other.query(points)
    return (cp.distance <= distance) & ~cp.on_boundary & (np.einsum("ij,ij->i", normals, cp.normal) >= cos_min)


def _clean(n_vertices: int, faces: IntArray, covered: np.ndarray) -> IntArray:
    keep = faces[covered[faces].all(axis=1)]
    if not len(keep):
        return keep
    labels = face_components(n_vertices, keep)
    counts = np.bincount(labels)
    return keep[counts[labels] >= max(1, MIN_PATCH * len(keep))]


def find_overlap(nodes: FloatArray, faces: IntArray, target: TriangleSurface, distance_mm: float = OVERLAP_MM,
                 max_angle_deg: float = MAX_ANGLE_DEG) -> Overlap:
    """The overlap of the template surface (``nodes`` aligned, m; ``faces``) and ``target``."""
    faces = np.asarray(faces, np.int64)
    d = distance_mm * 1e-3
    cos_min = float(np.cos(np.radians(max_angle_deg)))
    tv, tf = compact(nodes, faces)
    used = np.unique(faces)
    t_index = TriangleMeshIndex(target.vertices, target.faces, k=8)
    s_index = TriangleMeshIndex(tv, tf, k=8)
    cov_t = np.zeros(len(nodes), dtype=bool)
    cov_t[used] = _covered(nodes[used], vertex_normals(nodes, faces)[used], t_index, d, cos_min)
    cov_s = _covered(target.vertices, vertex_normals(target.vertices, target.faces), s_index, d, cos_min)
    tfaces = _clean(len(nodes), faces, cov_t)
    sfaces = _clean(len(target.vertices), np.asarray(target.faces, np.int64), cov_s)
    tvert, svert = np.unique(tfaces), np.unique(sfaces)
    s_used = np.unique(target.faces)
    return Overlap(tfaces, sfaces, tvert, svert, len(tvert) / max(len(used), 1), len(svert) / max(len(s_used), 1), distance_mm)
