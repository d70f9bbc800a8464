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

from converter.geometry import FaceTable, dot3, triangle_params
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
    idx = np.asarray(faces).ravel()
    w = np.repeat(fn, 3, axis=0)
    n = len(vertices)
    vn = np.stack([np.bincount(idx, weights=w[:, k], minlength=n) for k in range(3)], axis=1)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def boundary_vertices(n_vertices: int, faces: IntArray) -> NDArrayBool:
    """Mask (V,) of vertices on an open boundary edge (an edge used by one face only)."""
    faces = np.asarray(faces, dtype=np.int64)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    keys, counts = np.unique(edges[:, 0] * max(n_vertices, 1) + edges[:, 1], return_counts=True)
    single = keys[counts == 1]
    mask = np.zeros(n_vertices, dtype=bool)
    mask[single // max(n_vertices, 1)] = True
    mask[single % max(n_vertices, 1)] = True
    return mask


class TriangleMeshIndex:
    """Closest-point index of one triangle mesh (``vertices`` (V, 3) m, ``faces`` (F, 3))."""

    def __init__(self, vertices: FloatArray, faces: IntArray, k: int = 3) -> None:
        self.faces = np.asarray(faces, dtype=np.int64)
        n = len(vertices)
        self.boundary = boundary_vertices(n, self.faces)
        self.vertex_faces = _vertex_face_table(n, self.faces)
        self._place(vertices, k)

    def _place(self, vertices: FloatArray, k: int) -> None:
        self.vertices = np.asarray(vertices, dtype=float)
        self.k = min(k, len(self.vertices))
        self.tree = cKDTree(self.vertices)
        self.normals = vertex_normals(self.vertices, self.faces)
        self._faces = FaceTable.of(self.vertices, self.faces)

    def moved(self, vertices: FloatArray) -> "TriangleMeshIndex":
        """The index of the same mesh with its vertices at ``vertices`` (V, 3): the topology
        (boundary, vertex-face table) is shared, only the geometry is rebuilt."""
        if len(vertices) != len(self.vertices):
            raise ValueError(f"moved: expected {len(self.vertices)} vertices, got {len(vertices)}")
        out = object.__new__(TriangleMeshIndex)
        out.faces, out.boundary, out.vertex_faces = self.faces, self.boundary, self.vertex_faces
        out._place(vertices, self.k)
        return out

    def query(self, points: FloatArray, chunk: int = 4096) -> ClosestPoints:
        """Closest points on the mesh to ``points`` (Q, 3), processed ``chunk`` points at a time."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(points) > chunk:
            parts = [self._query(points[i : i + chunk]) for i in range(0, len(points), chunk)]
            return ClosestPoints(*(np.concatenate([getattr(p, f) for p in parts]) for f in ClosestPoints.__dataclass_fields__))
        return self._query(points)

    def _query(self, points: FloatArray) -> ClosestPoints:
        q = len(points)
        if q == 0:
            z = np.zeros((0, 3))
            return ClosestPoints(z, np.zeros(0, np.int64), z, np.zeros(0), z, np.zeros(0, dtype=bool))
        _, nearest = self.tree.query(points, k=self.k)
        cand = self.vertex_faces[nearest.reshape(q, -1)].reshape(q, -1)  # (Q, k*valence), -1 padded
        qi, face = _unique_candidates(cand)
        s, t, d2 = triangle_params(points[qi], self._faces, face)
        best = _first_minimum(qi, d2, q)
        face, s, t = face[best], s[best], t[best]
        row = self._faces.table[face]
        point = row[:, 0:3] + s[:, None] * row[:, 3:6] + t[:, None] * row[:, 6:9]
        b = np.stack([1.0 - s - t, s, t], axis=1)
        diff = point - points
        d2 = dot3(diff, diff)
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
        return ClosestPoints(point, face, b, np.sqrt(d2), normal, on_boundary)


def _first_minimum(group: IntArray, value: FloatArray, n_groups: int) -> IntArray:
    """Index of the first smallest ``value`` of each group; ``group`` (P,) sorted, covering 0..n-1."""
    start = np.searchsorted(group, np.arange(n_groups))
    low = np.minimum.reduceat(value, start)
    hit = np.flatnonzero(value <= low[group])
    return hit[np.searchsorted(group[hit], np.arange(n_groups))]


def _unique_candidates(cand: IntArray) -> tuple[IntArray, IntArray]:
    """Distinct (query, face) pairs of a -1-padded candidate table (Q, M), sorted by query then
    face; a query without any candidate gets face 0 (meshes with isolated vertices)."""
    c = np.sort(cand, axis=1)
    keep = c >= 0
    keep[:, 1:] &= c[:, 1:] != c[:, :-1]
    empty = ~keep.any(axis=1)
    if empty.any():
        c[empty, -1] = 0
        keep[empty, -1] = True
    qi, col = np.nonzero(keep)
    return qi, c[qi, col]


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
