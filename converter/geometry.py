"""Small exact geometry kernels shared across the package (vectorised numpy)."""

from __future__ import annotations

import numpy as np


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Exact closest points on triangles (a, b, c) to points ``p`` (all (..., 3), broadcast).

    Region-based algorithm (Ericson, *Real-Time Collision Detection*, 5.1.5), vectorised.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = p - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_in, w_in = vb * denom, vc * denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    out = a + ab * v_in[..., None] + ac * w_in[..., None]
    # edge and vertex regions, later assignments take precedence in the order below
    region_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out = np.where(region_bc[..., None], b + (c - b) * t_bc[..., None], out)
    region_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out = np.where(region_ac[..., None], a + ac * t_ac[..., None], out)
    region_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out = np.where(region_ab[..., None], a + ab * t_ab[..., None], out)
    out = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, out)
    return out


def closest_points_on_mesh(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                           chunk: int = 2_000_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest points of ``points`` (P,3) on a triangle mesh, by brute force over all faces.

    Returns (closest (P,3), distance (P,), face index (P,)). Memory is bounded by processing
    ``chunk`` point-face pairs at a time. Intended for up to ~1e4 points on meshes of ~1e4 faces.
    """
    points = np.asarray(points, float).reshape(-1, 3)
    tri = np.asarray(vertices, float)[np.asarray(faces)]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    step = max(1, chunk // max(1, len(faces)))
    best = np.empty_like(points)
    dist = np.empty(len(points))
    face = np.empty(len(points), dtype=int)
    for s in range(0, len(points), step):
        p = points[s:s + step, None, :]
        q = closest_point_on_triangles(p, a[None], b[None], c[None])
        d2 = ((q - p) ** 2).sum(-1)
        k = d2.argmin(axis=1)
        rows = np.arange(len(k))
        best[s:s + step] = q[rows, k]
        dist[s:s + step] = np.sqrt(d2[rows, k])
        face[s:s + step] = k
    return best, dist, face
