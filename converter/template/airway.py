"""Airway mucosa skin of the FRANK template, and the geometric helpers shared by the soft parts.

The airway (``jawTongue/geometry/badinairwaylips_morphed_n.obj``: metres, Badin frame, 8064
vertices, 15315 triangles, open) is not simulated: each vertex follows its *master* parts by
distance-weighted skinning (Tang 2017, eq. 2.7; ArtiSynth ``SkinMeshBody`` as used by
``jawTongue/AirwaySkinDemo``; notes §6):

* for every vertex v and master i the distance d_i from v to the master's surface at rest is
  computed (rigid masters: the part mesh posed by ``RigidPart.pose``; soft masters: the boundary
  surface of the FEM, 0 for a vertex inside the FEM);
* the weights are inverse-square relative to the nearest master, w_i = (d_min / d_i)^2 (so the
  nearest master gets 1), then normalised to sum to 1;
* for a soft master the vertex is bound to the nearest point of the FEM (the containing element's
  shape functions if the vertex is inside, else the nearest boundary point's element), stored as an
  :class:`~converter.template.model.EmbeddedPoint` (displacement form: v = v0 + sum_i N_i (x_i - x_i0)).

This module also holds the small, vectorised geometry helpers used by the soft-part builders
(:mod:`converter.template.palate`, :mod:`converter.template.face`): shape functions of linear
tets, wedges and hexes, locating points in an FEM (:func:`embed_points`), nearest boundary points
(:func:`nearest_boundary_points`) and exact point-to-triangle-mesh distances
(:func:`closest_points_on_mesh`). All lengths are in the units of the inputs (metres in frankmj).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from converter.data import fetch
from converter.errors import DataError, FormatError
from converter.template.model import (
    EmbeddedPoint,
    Provenance,
    SkinSurface,
    SoftPart,
    SurfaceMesh,
    Template,
)

AIRWAY_OBJ = "jawTongue/geometry/badinairwaylips_morphed_n.obj"
DEFAULT_MASTERS: tuple[str, ...] = ("jaw", "maxilla", "tongue", "soft_palate", "face")
"""Masters of the airway skin, in order (thesis §2.2.1; notes §6), when present in the template."""

MIN_DISTANCE = 1e-6
"""Distances below this (m) are clamped to it in the weight formula (vertex on / inside a master)."""

# ---------------------------------------------------------------------------------------------
# OBJ reading


def read_obj(path: str | Path) -> SurfaceMesh:
    """Read the vertices and faces of a Wavefront OBJ (polygons fan-triangulated, 0-based).

    Vertex order is kept exactly (texture/normal indices are ignored, so texture seams do not split
    vertices). Units are those of the file.
    """
    # TODO: replace by converter.io.surface.read_surface once it exists.
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.startswith("v "):
                parts = line.split()
                if len(parts) < 4:
                    raise FormatError(path, "vertex line with fewer than 3 coordinates", lineno)
                verts.append([float(p) for p in parts[1:4]])
            elif line.startswith("f "):
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                if len(idx) < 3 or min(idx) < 1:
                    raise FormatError(path, "face needs >= 3 positive vertex indices", lineno)
                faces.extend([idx[0] - 1, idx[k] - 1, idx[k + 1] - 1] for k in range(1, len(idx) - 1))
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if f.size and f.max() >= len(v):
        raise FormatError(path, f"face index {f.max() + 1} exceeds the {len(v)} vertices")
    return SurfaceMesh(vertices=v, faces=f)


# ---------------------------------------------------------------------------------------------
# Shape functions of linear elements (node orders of converter.quality / model.py)

_HEX_SIGNS = np.array(
    [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1), (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)],
    dtype=np.float64,
)
_START = {"tet": (0.25, 0.25, 0.25), "wedge": (1 / 3, 1 / 3, 0.0), "hex": (0.0, 0.0, 0.0)}


def shape_functions(kind: str, xi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Shape functions N (P, k) at natural coordinates ``xi`` (P, 3).

    tet: xi = barycentric (l1, l2, l3), N = (1 - l1 - l2 - l3, l1, l2, l3);
    wedge (I J K M N O): xi = (r, s, t), N = lambda(r, s) (1 -/+ t) / 2, t in [-1, 1];
    hex (VTK/ANSYS I..P): xi in [-1, 1]^3, trilinear.
    """
    xi = np.atleast_2d(xi)
    if kind == "tet":
        return np.column_stack([1.0 - xi.sum(1), xi])
    if kind == "wedge":
        lam = np.column_stack([1.0 - xi[:, 0] - xi[:, 1], xi[:, 0], xi[:, 1]])
        lo, hi = 0.5 * (1.0 - xi[:, 2:3]), 0.5 * (1.0 + xi[:, 2:3])
        return np.hstack([lam * lo, lam * hi])
    if kind == "hex":
        return np.prod(1.0 + _HEX_SIGNS[None] * xi[:, None, :], axis=2) / 8.0
    raise ValueError(f"no shape functions for element type {kind!r}")


def shape_derivatives(kind: str, xi: NDArray[np.float64]) -> NDArray[np.float64]:
    """dN/dxi, shape (P, k, 3)."""
    xi = np.atleast_2d(xi)
    p = len(xi)
    if kind == "tet":
        d = np.zeros((p, 4, 3))
        d[:, 0, :] = -1.0
        d[:, 1:, :] = np.eye(3)[None]
        return d
    if kind == "wedge":
        lam = np.column_stack([1.0 - xi[:, 0] - xi[:, 1], xi[:, 0], xi[:, 1]])
        dlam = np.array([(-1.0, -1.0), (1.0, 0.0), (0.0, 1.0)])
        d = np.zeros((p, 6, 3))
        for layer, sign in ((0, -1.0), (1, 1.0)):
            h = 0.5 * (1.0 + sign * xi[:, 2])
            d[:, 3 * layer : 3 * layer + 3, 0] = dlam[None, :, 0] * h[:, None]
            d[:, 3 * layer : 3 * layer + 3, 1] = dlam[None, :, 1] * h[:, None]
            d[:, 3 * layer : 3 * layer + 3, 2] = lam * 0.5 * sign
        return d
    if kind == "hex":
        f = 1.0 + _HEX_SIGNS[None] * xi[:, None, :]  # (P, 8, 3)
        d = np.empty((p, 8, 3))
        d[..., 0] = _HEX_SIGNS[None, :, 0] * f[..., 1] * f[..., 2] / 8.0
        d[..., 1] = _HEX_SIGNS[None, :, 1] * f[..., 0] * f[..., 2] / 8.0
        d[..., 2] = _HEX_SIGNS[None, :, 2] * f[..., 0] * f[..., 1] / 8.0
        return d
    raise ValueError(f"no shape functions for element type {kind!r}")


def _inside(kind: str, xi: NDArray[np.float64], tol: float) -> NDArray[np.bool_]:
    if kind == "tet":
        return (xi >= -tol).all(1) & (xi.sum(1) <= 1.0 + tol)
    if kind == "wedge":
        return (xi[:, :2] >= -tol).all(1) & (xi[:, :2].sum(1) <= 1.0 + tol) & (np.abs(xi[:, 2]) <= 1.0 + tol)
    return (np.abs(xi) <= 1.0 + tol).all(1)


def _clamp(kind: str, xi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Clamp natural coordinates into the element's reference domain."""
    xi = xi.copy()
    if kind == "hex":
        return np.clip(xi, -1.0, 1.0)
    k = 3 if kind == "tet" else 2
    xi[:, :k] = np.clip(xi[:, :k], 0.0, None)
    s = xi[:, :k].sum(1)
    over = s > 1.0
    xi[over, :k] /= s[over, None]
    if kind == "wedge":
        xi[:, 2] = np.clip(xi[:, 2], -1.0, 1.0)
    return xi


def natural_coordinates(
    kind: str, elem_xyz: NDArray[np.float64], points: NDArray[np.float64], iters: int = 25
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Natural coordinates of ``points`` (P, 3) in elements ``elem_xyz`` (P, k, 3) by Newton.

    Returns (xi (P, 3), residual distance (P,)). Exact in one step for tets.
    """
    xi = np.tile(np.asarray(_START[kind]), (len(points), 1))
    for _ in range(1 if kind == "tet" else iters):
        n = shape_functions(kind, xi)
        r = points - np.einsum("pk,pkj->pj", n, elem_xyz)
        jac = np.einsum("pkj,pki->pji", elem_xyz, shape_derivatives(kind, xi))  # dX/dxi
        ok = np.abs(np.linalg.det(jac)) > 1e-30
        step = np.zeros_like(xi)
        step[ok] = np.linalg.solve(jac[ok], r[ok][..., None])[..., 0]
        xi = xi + np.clip(step, -2.0, 2.0)
    res = points - np.einsum("pk,pkj->pj", shape_functions(kind, xi), elem_xyz)
    return xi, np.linalg.norm(res, axis=1)


# ---------------------------------------------------------------------------------------------
# Locating points in an FEM

_FACES = {
    "tet": [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)],
    "wedge": [(0, 1, 2), (3, 4, 5), (0, 1, 4, 3), (1, 2, 5, 4), (2, 0, 3, 5)],
    "hex": [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)],
}


@dataclass
class Location:
    """Where points lie relative to an FEM (arrays indexed like the query points).

    ``kind``/``element``: the element holding the (projected) point; ``xi``: its natural
    coordinates; ``inside``: the point lies in the element (within tolerance); ``position``: the
    located point (the point itself when inside, else its projection onto the FEM boundary);
    ``distance``: |point - position| (0 inside).
    """

    kind: NDArray[np.str_]
    element: NDArray[np.int64]
    xi: NDArray[np.float64]
    inside: NDArray[np.bool_]
    position: NDArray[np.float64]
    distance: NDArray[np.float64]


def _cell_arrays(cells: dict[str, NDArray]) -> list[tuple[str, NDArray[np.int64]]]:
    out = []
    for kind, conn in cells.items():
        conn = np.asarray(conn, dtype=np.int64)
        if conn.size == 0:
            continue
        if kind not in _FACES:
            raise ValueError(f"element type {kind!r} is not supported for embedding")
        out.append((kind, conn))
    return out


def boundary_triangles(cells: dict[str, NDArray]) -> tuple[NDArray[np.int64], list[tuple[str, int]], NDArray[np.int64]]:
    """Boundary faces of a mixed mesh, triangulated.

    Returns (triangles (F, 3) node indices, owners list [(kind, element)] per *face*,
    tri_face (F,) index into owners for each triangle).
    """
    keys: dict[tuple[int, ...], list] = {}
    for kind, conn in _cell_arrays(cells):
        for lf in _FACES[kind]:
            fv = conn[:, list(lf)]
            for e, row in enumerate(fv):
                key = tuple(sorted(row.tolist()))
                entry = keys.get(key)
                if entry is None:
                    keys[key] = [row, kind, e, 1]
                else:
                    entry[3] += 1
    tris: list[list[int]] = []
    owner: list[tuple[str, int]] = []
    tri_face: list[int] = []
    for row, kind, e, count in keys.values():
        if count != 1:
            continue
        fi = len(owner)
        owner.append((kind, e))
        r = row.tolist()
        for k in range(1, len(r) - 1):
            tris.append([r[0], r[k], r[k + 1]])
            tri_face.append(fi)
    return np.asarray(tris, dtype=np.int64), owner, np.asarray(tri_face, dtype=np.int64)


def _closest_on_triangles(p: NDArray, a: NDArray, b: NDArray, c: NDArray) -> NDArray:
    """Closest points on triangles (a, b, c) to points p, all (..., 3) (Ericson, RTCD 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("...i,...i", ab, ap)
    d2 = np.einsum("...i,...i", ac, ap)
    bp = p - b
    d3 = np.einsum("...i,...i", ab, bp)
    d4 = np.einsum("...i,...i", ac, bp)
    cp = p - c
    d5 = np.einsum("...i,...i", ab, cp)
    d6 = np.einsum("...i,...i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        out = a + ab * v[..., None] + ac * w[..., None]  # interior
        # edge regions
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
    conds = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (d6 >= 0) & (d5 <= d6),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
    ]
    vals = [a, b, c, a + ab * t_ab[..., None], a + ac * t_ac[..., None], b + (c - b) * t_bc[..., None]]
    # apply in reverse priority so the first matching condition wins
    for cond, val in reversed(list(zip(conds, vals))):
        out = np.where(cond[..., None], val, out)
    return out


def closest_points_on_mesh(
    vertices: NDArray[np.float64], triangles: NDArray[np.int64], points: NDArray[np.float64], k0: int = 8
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Exact closest points of ``points`` (P, 3) on a triangle mesh.

    An upper bound per point comes from the ``k0`` triangles with the nearest centroids; every
    triangle whose lower bound |p - centroid| - radius does not exceed it (found with KD-tree ball
    queries per triangle-size class) is then tested exactly, so the result is the true nearest point. Returns (closest (P, 3), distance (P,), triangle
    index (P,)).
    """
    v = np.asarray(vertices, float)
    t = np.asarray(triangles, np.int64)
    pts = np.atleast_2d(np.asarray(points, float))
    tri = v[t]  # (F, 3, 3)
    cen = tri.mean(1)
    rad = np.linalg.norm(tri - cen[:, None], axis=2).max(1)
    k = min(k0, len(t))
    _, ic = cKDTree(cen).query(pts, k=k)
    ic = ic.reshape(len(pts), -1)
    q = _closest_on_triangles(pts[:, None, :], tri[ic, 0], tri[ic, 1], tri[ic, 2])
    upper = np.linalg.norm(q - pts[:, None, :], axis=2).min(1)
    # candidate triangles by radius class: centroid within upper + radius of the class
    pi_all: list[NDArray[np.int64]] = []
    ti_all: list[NDArray[np.int64]] = []
    edges = np.unique(np.quantile(rad, [0.5, 0.9, 0.99, 1.0]))
    lo = -np.inf
    for hi in edges:
        members = np.where((rad > lo) & (rad <= hi))[0]
        lo = hi
        if not len(members):
            continue
        lists = cKDTree(cen[members]).query_ball_point(pts, upper * (1 + 1e-9) + 1e-12 + rad[members].max())
        lens = np.fromiter((len(x) for x in lists), np.int64, len(lists))
        if lens.sum() == 0:
            continue
        pi = np.repeat(np.arange(len(pts)), lens)
        ti = members[np.concatenate([np.asarray(x, np.int64) for x in lists])]
        keep = np.linalg.norm(pts[pi] - cen[ti], axis=1) - rad[ti] <= upper[pi] * (1 + 1e-9) + 1e-12
        pi_all.append(pi[keep])
        ti_all.append(ti[keep])
    pi = np.concatenate(pi_all)
    ti = np.concatenate(ti_all)
    qq = _closest_on_triangles(pts[pi], tri[ti, 0], tri[ti, 1], tri[ti, 2])
    dd = np.linalg.norm(qq - pts[pi], axis=1)
    order = np.lexsort((dd, pi))
    first = order[np.r_[True, pi[order][1:] != pi[order][:-1]]]
    best = np.full(len(pts), np.inf)
    best_p = np.zeros_like(pts)
    best_t = np.zeros(len(pts), np.int64)
    best[pi[first]], best_p[pi[first]], best_t[pi[first]] = dd[first], qq[first], ti[first]
    return best_p, best, best_t


def nearest_boundary_points(
    nodes: NDArray[np.float64], cells: dict[str, NDArray], points: NDArray[np.float64]
) -> Location:
    """Project ``points`` onto the FEM boundary and express the projections in their elements.

    ``inside`` is False for every point here; ``distance`` is the distance to the boundary.
    """
    tris, owner, tri_face = boundary_triangles(cells)
    proj, dist, ti = closest_points_on_mesh(nodes, tris, points)
    own = [owner[f] for f in tri_face[ti]]
    kinds = np.array([o[0] for o in own])
    elems = np.array([o[1] for o in own], dtype=np.int64)
    xi = np.zeros((len(points), 3))
    pos = proj.copy()
    conn = dict(_cell_arrays(cells))
    for kind in np.unique(kinds):
        sel = np.where(kinds == kind)[0]
        ex = nodes[conn[kind][elems[sel]]]
        x, _ = natural_coordinates(kind, ex, proj[sel])
        x = _clamp(kind, x)
        xi[sel] = x
        pos[sel] = np.einsum("pk,pkj->pj", shape_functions(kind, x), ex)
    return Location(kinds, elems, xi, np.zeros(len(points), bool), pos, np.linalg.norm(points - pos, axis=1))


def locate_points(
    nodes: NDArray[np.float64], cells: dict[str, NDArray], points: NDArray[np.float64], tol: float = 1e-9
) -> Location:
    """Find the element containing each point; points in no element are projected on the boundary.

    ``tol`` is the natural-coordinate tolerance of the containment test. Candidate elements are
    those whose bounding box (grown by 1e-9 of the mesh size) holds the point.
    """
    nodes = np.asarray(nodes, float)
    pts = np.atleast_2d(np.asarray(points, float))
    n = len(pts)
    found = np.zeros(n, bool)
    kinds = np.full(n, "", dtype="<U8")
    elems = np.full(n, -1, np.int64)
    xis = np.zeros((n, 3))
    pad = 1e-9 * float(np.ptp(nodes, axis=0).max())
    for kind, conn in _cell_arrays(cells):
        ex = nodes[conn]
        lo, hi = ex.min(1) - pad, ex.max(1) + pad
        for start in range(0, n, 256):
            idx = np.arange(start, min(start + 256, n))
            idx = idx[~found[idx]]
            if not len(idx):
                continue
            m = ((pts[idx, None, :] >= lo[None]) & (pts[idx, None, :] <= hi[None])).all(2)
            pi, ei = np.nonzero(m)
            if not len(pi):
                continue
            xi, res = natural_coordinates(kind, ex[ei], pts[idx[pi]])
            ok = _inside(kind, xi, tol) & (res <= 1e-9 + 1e-6 * pad)
            for p_local, e, x in zip(pi[ok], ei[ok], xi[ok]):
                p = idx[p_local]
                if not found[p]:
                    found[p], kinds[p], elems[p], xis[p] = True, kind, e, x
    loc = Location(kinds, elems, xis, found.copy(), pts.copy(), np.zeros(n))
    if (~found).any():
        out = np.where(~found)[0]
        nb = nearest_boundary_points(nodes, cells, pts[out])
        loc.kind[out], loc.element[out], loc.xi[out] = nb.kind, nb.element, nb.xi
        loc.position[out], loc.distance[out] = nb.position, nb.distance
    return loc


def embedded_points(part: str, cells: dict[str, NDArray], loc: Location, which: NDArray | None = None) -> list[EmbeddedPoint]:
    """:class:`EmbeddedPoint` objects (element nodes + shape-function weights) for located points.

    Weights below 1e-12 in magnitude are dropped and the rest renormalised to sum to 1; ``rest`` is
    ``loc.position`` (the point itself when inside, its boundary projection otherwise).
    """
    conn = dict(_cell_arrays(cells))
    idx = np.arange(len(loc.element)) if which is None else np.asarray(which)
    out: list[EmbeddedPoint] = []
    for i in idx:
        kind = str(loc.kind[i])
        w = shape_functions(kind, loc.xi[i : i + 1])[0]
        nodes = conn[kind][loc.element[i]]
        keep = np.abs(w) > 1e-12
        w = w[keep] / w[keep].sum()
        out.append(EmbeddedPoint(part=part, nodes=nodes[keep].copy(), weights=w, rest=loc.position[i].copy()))
    return out


# ---------------------------------------------------------------------------------------------
# Skinning


def _rigid_world_mesh(template: Template, name: str) -> SurfaceMesh:
    part = template.rigid[name]
    pose = np.asarray(part.pose, float)
    v = part.mesh.vertices @ pose[:3, :3].T + pose[:3, 3]
    return SurfaceMesh(vertices=v, faces=part.mesh.faces)


def skin_weights(distances: NDArray[np.float64]) -> NDArray[np.float64]:
    """Thesis eq. 2.7 weights from master distances ``(V, M)`` (m): w = (d_min/d)^2, normalised.

    Distances are clamped below at :data:`MIN_DISTANCE`, so a vertex on or inside a master is bound
    (almost) entirely to it.
    """
    d = np.maximum(np.asarray(distances, float), MIN_DISTANCE)
    w = (d.min(axis=1, keepdims=True) / d) ** 2
    return w / w.sum(axis=1, keepdims=True)


def soft_master_binding(part: SoftPart, points: NDArray[np.float64]) -> tuple[NDArray[np.float64], list[EmbeddedPoint]]:
    """Distances (0 inside) from ``points`` to a soft part and their nearest-point embeddings."""
    loc = locate_points(part.nodes, part.cells, points)
    return loc.distance, embedded_points(part.name, part.cells, loc)


def build_airway(
    template: Template,
    masters: tuple[str, ...] = DEFAULT_MASTERS,
    mesh: SurfaceMesh | None = None,
    name: str = "airway",
) -> SkinSurface:
    """Skin the Badin airway surface to the parts of ``template`` named in ``masters``.

    Args:
        template: parts at rest (rigid meshes posed by ``RigidPart.pose``; soft nodes in world).
        masters: candidate master names, in order; those absent from the template are skipped.
        mesh: the surface to skin (m, world at rest); default the Badin airway OBJ.
        name: name of the returned skin.

    Returns:
        A :class:`SkinSurface` whose ``weights`` (V, M) follow thesis eq. 2.7 and whose
        ``embeddings`` bind every vertex to each soft master's nearest point.

    Raises:
        DataError: no master of ``masters`` is present in the template.
    """
    sources: tuple[str, ...] = ()
    if mesh is None:
        mesh = read_obj(fetch(AIRWAY_OBJ))
        sources = (AIRWAY_OBJ,)
    present = [m for m in masters if m in template.rigid or m in template.soft]
    if not present:
        raise DataError(f"template {template.name!r} has none of the airway masters {masters}")
    v = np.asarray(mesh.vertices, float)
    dist = np.zeros((len(v), len(present)))
    embeddings: dict[str, list[EmbeddedPoint]] = {}
    for j, m in enumerate(present):
        if m in template.rigid:
            wm = _rigid_world_mesh(template, m)
            _, dist[:, j], _ = closest_points_on_mesh(wm.vertices, wm.faces, v)
        else:
            dist[:, j], embeddings[m] = soft_master_binding(template.soft[m], v)
    prov = Provenance(
        sources=sources,
        source_units="m",
        notes="skinning weights: thesis eq. 2.7, w_i = (d_min/d_i)^2 normalised; masters "
        + ", ".join(present),
    )
    return SkinSurface(name=name, mesh=mesh, masters=present, weights=skin_weights(dist), embeddings=embeddings, provenance=prov)
