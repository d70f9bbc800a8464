"""Small exact geometry kernels shared across the package (vectorised numpy)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Exact closest points on triangles (a, b, c) to points ``p`` (all (..., 3), broadcast).

    Region-based algorithm (Ericson, *Real-Time Collision Detection*, 5.1.5), vectorised. Divisions
    by zero (degenerate triangles) fall back to the first vertex of the edge / triangle.
    """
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


def closest_points_on_mesh(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                           k0: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest points of ``points`` (P,3) on a triangle mesh (``vertices`` (V,3), ``faces`` (F,3)).

    An upper bound per point comes from the ``k0`` triangles with the nearest centroids; every
    triangle whose lower bound |p - centroid| - radius does not exceed it (found with KD-tree ball
    queries per triangle-size class) is then tested exactly with :func:`closest_point_on_triangles`,
    so the result is the true nearest point. Returns (closest (P,3), distance (P,), face index (P,)).
    """
    v = np.asarray(vertices, float)
    t = np.asarray(faces, np.int64)
    pts = np.asarray(points, float).reshape(-1, 3)
    tri = v[t]  # (F, 3, 3)
    cen = tri.mean(1)
    rad = np.linalg.norm(tri - cen[:, None], axis=2).max(1)
    k = min(k0, len(t))
    _, ic = cKDTree(cen).query(pts, k=k)
    ic = ic.reshape(len(pts), -1)
    q = closest_point_on_triangles(pts[:, None, :], tri[ic, 0], tri[ic, 1], tri[ic, 2])
    upper = np.linalg.norm(q - pts[:, None, :], axis=2).min(1)
    # candidate triangles by radius class: centroid within upper + radius of the class
    pi_all: list[np.ndarray] = []
    ti_all: list[np.ndarray] = []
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
    qq = closest_point_on_triangles(pts[pi], tri[ti, 0], tri[ti, 1], tri[ti, 2])
    dd = np.linalg.norm(qq - pts[pi], axis=1)
    order = np.lexsort((dd, pi))  # by point, nearest first
    first = order[np.r_[True, pi[order][1:] != pi[order][:-1]]]
    best = np.full(len(pts), np.inf)
    best_p = np.zeros_like(pts)
    best_t = np.zeros(len(pts), np.int64)
    best[pi[first]], best_p[pi[first]], best_t[pi[first]] = dd[first], qq[first], ti[first]
    return best_p, best, best_t
