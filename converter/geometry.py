"""Small exact geometry kernels shared across the package (vectorised numpy)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (..., 3) arrays (faster than einsum for small last axes)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


@dataclass(frozen=True)
class FaceTable:
    """Per-face constants of the closest-point projection (computed once per mesh state): one row
    per face, ``[a (3), ab (3), ac (3), |ab|^2, ab.ac, |ac|^2, 1/(|ab|^2|ac|^2 - (ab.ac)^2)]``, so
    a query gathers one contiguous row per candidate."""

    table: np.ndarray  # (F, 13)

    @staticmethod
    def of(vertices: np.ndarray, faces: np.ndarray) -> FaceTable:
        return FaceTable.of_triangles(vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]])

    @staticmethod
    def of_triangles(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> FaceTable:
        """The table of triangles given by their corners (F, 3) each."""
        ab, ac = b - a, c - a
        d00, d01, d11 = dot3(ab, ab), dot3(ab, ac), dot3(ac, ac)
        den = d00 * d11 - d01 * d01
        # degenerate (collinear or coincident) corners: NaN makes the plane projection "not inside",
        # so such a triangle is handled as its edges (a segment or a point)
        with np.errstate(divide="ignore"):
            inv_den = np.where(den > 1e-300, 1.0 / np.where(den > 1e-300, den, 1.0), np.nan)
        return FaceTable(np.concatenate([a, ab, ac, np.stack([d00, d01, d11, inv_den], axis=1)], axis=1))


def triangle_params(p: np.ndarray, fd: FaceTable, face: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest points on triangles ``face`` (P,) of ``fd`` to points ``p`` (P, 3) as ``a + s ab + t ac``.

    Returns ``(s, t, d2)``, ``d2`` the squared distance. The projection on the plane where it
    falls inside the triangle, otherwise the closest of the projections on the edges ab, bc, ca
    (the first on ties). Everything follows from the dot products of ``ap``, ``ab`` and ``ac``.
    This is the package's one point-triangle kernel (template embedding and markers, contact
    patches, registration correspondences).
    """
    row = fd.table[face]
    ap = p - row[:, 0:3]
    ab, ac = row[:, 3:6], row[:, 6:9]
    d20, d21, dpp = dot3(ap, ab), dot3(ap, ac), dot3(ap, ap)
    d00, d01, d11, inv = row[:, 9], row[:, 10], row[:, 11], row[:, 12]
    s = (d11 * d20 - d01 * d21) * inv
    t = (d00 * d21 - d01 * d20) * inv
    inside = (s >= 0) & (t >= 0) & (s + t <= 1)
    # edge ab: a + e ab; edge bc: b + e (c - b); edge ca: c + e (a - c)
    e_ab = np.clip(d20 / np.maximum(d00, 1e-300), 0.0, 1.0)
    bp_e = d21 - d20 - d01 + d00
    len_bc = np.maximum(d11 - 2.0 * d01 + d00, 1e-300)
    e_bc = np.clip(bp_e / len_bc, 0.0, 1.0)
    cp_e = d11 - d21  # (p - c) . (a - c)
    e_ca = np.clip(cp_e / np.maximum(d11, 1e-300), 0.0, 1.0)
    dist = np.stack(
        [
            dpp - 2.0 * e_ab * d20 + e_ab * e_ab * d00,
            (dpp - 2.0 * d20 + d00) - 2.0 * e_bc * bp_e + e_bc * e_bc * len_bc,
            (dpp - 2.0 * d21 + d11) - 2.0 * e_ca * cp_e + e_ca * e_ca * d11,
        ]
    )
    k = np.argmin(dist, axis=0)
    es = np.where(k == 0, e_ab, np.where(k == 1, 1.0 - e_bc, 0.0))
    et = np.where(k == 0, 0.0, np.where(k == 1, e_bc, 1.0 - e_ca))
    d_edge = np.take_along_axis(dist, k[None], axis=0)[0]
    s = np.where(inside, s, es)  # (degenerate triangles are never "inside": their s, t are NaN)
    t = np.where(inside, t, et)
    d_plane = dpp - 2.0 * (s * d20 + t * d21) + s * s * d00 + 2.0 * s * t * d01 + t * t * d11
    return s, t, np.maximum(np.where(inside, d_plane, d_edge), 0.0)


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Exact closest points on triangles (a, b, c) to points ``p`` (all (..., 3), broadcast).

    :func:`triangle_params` on the broadcast pairs.
    """
    p, a, b, c = np.broadcast_arrays(*(np.asarray(x, float) for x in (p, a, b, c)))
    shape = p.shape
    p, a, b, c = (x.reshape(-1, 3) for x in (p, a, b, c))
    fd = FaceTable.of_triangles(a, b, c)
    s, t, _ = triangle_params(p, fd, np.arange(len(p)))
    return (a + s[:, None] * fd.table[:, 3:6] + t[:, None] * fd.table[:, 6:9]).reshape(shape)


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
