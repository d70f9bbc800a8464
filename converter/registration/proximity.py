"""Closest-point queries on triangle meshes (vectorised, KD-tree accelerated).

A query point is projected onto every triangle incident to its ``k`` nearest mesh vertices and the
nearest projection is kept. This is exact whenever the closest triangle touches one of those
vertices, which holds for the reasonably uniform meshes used here (and always once a point lies
on the surface near a vertex); ``k`` trades speed for robustness on stretched meshes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from converter.registration.elements import FloatArray, IntArray

NDArrayBool = np.ndarray


@dataclass(frozen=True)
class ClosestPoints:
    """Result of a closest-point query: per query ``point`` (Q, 3) m on the mesh, ``face`` (Q,),
    barycentric ``bary`` (Q, 3), ``distance`` (Q,) m, unit ``normal`` (Q, 3) (interpolated vertex
    normals) and ``on_boundary`` (Q,) true where the point lies on an open-boundary edge."""

    point: FloatArray
    face: IntArray
    bary: FloatArray
    distance: FloatArray
    normal: FloatArray
    on_boundary: NDArrayBool


def face_normals(vertices: FloatArray, faces: IntArray, unit: bool = True) -> FloatArray:
    """Face normals (F, 3); length twice the area when ``unit`` is false."""
    n = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    if unit:
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return n


def vertex_normals(vertices: FloatArray, faces: IntArray) -> FloatArray:
    """Area-weighted unit vertex normals (V, 3)."""
    fn = face_normals(vertices, faces, unit=False)
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def boundary_vertices(n_vertices: int, faces: IntArray) -> NDArrayBool:
    """Mask (V,) of vertices on an open boundary edge (an edge used by one face only)."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    mask = np.zeros(n_vertices, dtype=bool)
    mask[uniq[counts == 1].ravel()] = True
    return mask


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


@dataclass(frozen=True)
class _FaceData:
    """Per-face constants of the closest-point projection (computed once per mesh state)."""

    a: FloatArray
    ab: FloatArray
    ac: FloatArray
    d00: FloatArray
    d01: FloatArray
    d11: FloatArray
    inv_den: FloatArray
    inv_len2: FloatArray  # (F, 3) 1/|edge|^2 of edges ab, bc, ca

    @staticmethod
    def of(vertices: FloatArray, faces: IntArray) -> "_FaceData":
        a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
        ab, ac = b - a, c - a
        d00, d01, d11 = _dot(ab, ab), _dot(ab, ac), _dot(ac, ac)
        inv_den = 1.0 / np.maximum(d00 * d11 - d01 * d01, 1e-300)
        bc = c - b
        inv_len2 = 1.0 / np.maximum(np.stack([d00, _dot(bc, bc), d11], axis=1), 1e-300)
        return _FaceData(a, ab, ac, d00, d01, d11, inv_den, inv_len2)


def _project_triangles(p: FloatArray, fd: _FaceData, face: IntArray) -> tuple[FloatArray, FloatArray]:
    """Closest points on triangles ``face`` (...) to points p (..., 3); returns (point, barycentric)."""
    a, ab, ac = fd.a[face], fd.ab[face], fd.ac[face]
    ap = p - a
    d20, d21 = _dot(ap, ab), _dot(ap, ac)
    d00, d01, d11, inv = fd.d00[face], fd.d01[face], fd.d11[face], fd.inv_den[face]
    v = (d11 * d20 - d01 * d21) * inv
    w = (d00 * d21 - d01 * d20) * inv
    u = 1.0 - v - w
    inside = (u >= 0) & (v >= 0) & (w >= 0)
    best_pt = a + v[..., None] * ab + w[..., None] * ac
    diff = best_pt - p
    best_d = np.where(inside, _dot(diff, diff), np.inf)
    best_b = np.stack([u, v, w], axis=-1)
    if not inside.all():
        # edges ab, bc, ca in the local frame of vertex a: points a + s ab + t ac
        inv_len2 = fd.inv_len2[face]
        ends = ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))
        for k, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):
            (si, ti), (sj, tj) = ends[i], ends[j]
            e = (sj - si) * ab + (tj - ti) * ac
            e0 = si * ab + ti * ac
            t = np.clip(_dot(ap - e0, e) * inv_len2[..., k], 0.0, 1.0)
            q = a + e0 + t[..., None] * e
            dq_vec = q - p
            dq = _dot(dq_vec, dq_vec)
            better = dq < best_d
            if not better.any():
                continue
            bb = np.zeros(best_b.shape)
            bb[..., i] = 1 - t
            bb[..., j] = t
            best_pt = np.where(better[..., None], q, best_pt)
            best_b = np.where(better[..., None], bb, best_b)
            best_d = np.where(better, dq, best_d)
    return best_pt, best_b


class TriangleMeshIndex:
    """Closest-point index of one triangle mesh (``vertices`` (V, 3) m, ``faces`` (F, 3))."""

    def __init__(self, vertices: FloatArray, faces: IntArray, k: int = 3) -> None:
        self.vertices = np.asarray(vertices, dtype=float)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.k = min(k, len(self.vertices))
        self.tree = cKDTree(self.vertices)
        self.normals = vertex_normals(self.vertices, self.faces)
        self.boundary = boundary_vertices(len(self.vertices), self.faces)
        self.vertex_faces = _vertex_face_table(len(self.vertices), self.faces)
        self._faces = _FaceData.of(self.vertices, self.faces)

    def query(self, points: FloatArray, chunk: int = 4096) -> ClosestPoints:
        """Closest points on the mesh to ``points`` (Q, 3), processed ``chunk`` points at a time."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(points) > chunk:
            parts = [self._query(points[i : i + chunk]) for i in range(0, len(points), chunk)]
            return ClosestPoints(*(np.concatenate([getattr(p, f) for p in parts]) for f in ClosestPoints.__dataclass_fields__))
        return self._query(points)

    def _query(self, points: FloatArray) -> ClosestPoints:
        _, nearest = self.tree.query(points, k=self.k)
        nearest = nearest.reshape(len(points), -1)
        cand = self.vertex_faces[nearest].reshape(len(points), -1)  # (Q, k*valence), -1 padded
        valid = cand >= 0
        safe = np.where(valid, cand, 0)
        p = points[:, None, :]
        pt, bary = _project_triangles(p, self._faces, safe)
        diff = pt - p
        d2 = np.where(valid, _dot(diff, diff), np.inf)
        best = np.argmin(d2, axis=1)
        rows = np.arange(len(points))
        face = safe[rows, best]
        b = bary[rows, best]
        point = pt[rows, best]
        fv = self.faces[face]
        normal = np.einsum("qk,qki->qi", b, self.normals[fv])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
        # on an open boundary: the closest point lies on an edge whose two ends are boundary vertices
        on_edge = b < 1e-9
        bnd = self.boundary[fv]
        on_boundary = np.zeros(len(points), dtype=bool)
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            on_boundary |= on_edge[:, k] & bnd[:, i] & bnd[:, j]
        return ClosestPoints(point, face, b, np.sqrt(d2[rows, best]), normal, on_boundary)


def _vertex_face_table(n_vertices: int, faces: IntArray) -> IntArray:
    """(V, max_valence) table of faces incident to each vertex, padded with -1."""
    vf = faces.ravel()
    fid = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(vf, kind="stable")
    vf, fid = vf[order], fid[order]
    counts = np.bincount(vf, minlength=n_vertices)
    width = max(int(counts.max()) if counts.size else 1, 1)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(len(vf)) - start[vf]
    table = np.full((n_vertices, width), -1, dtype=np.int64)
    table[vf, slot] = fid
    return table


def point_to_surface_distance(points: FloatArray, vertices: FloatArray, faces: IntArray) -> FloatArray:
    """Distances (Q,) in m from ``points`` to the triangle surface (``vertices``, ``faces``)."""
    return TriangleMeshIndex(vertices, faces, k=8).query(points).distance
