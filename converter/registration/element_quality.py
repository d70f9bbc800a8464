"""Stand-in for :mod:`converter.quality` (being written concurrently), with the same API.

:func:`converter.registration.metrics.volume_quality` uses :func:`converter.quality.mesh_quality`
when that module exists and falls back to :func:`mesh_quality` here otherwise; delete this module
once ``converter.quality`` is in.

Definitions (Knupp / Verdict):

* corner matrix ``A_k`` = the three edges leaving node k (``elements.CORNERS``), ideal ``W_k`` the
  same for the ideal element; ``S_k = A_k W_k^-1``;
* mean ratio ``eta = min_k 3 det(S_k)^(2/3) / ||S_k||_F^2`` (0 if any ``det <= 0``); for a tet this
  is the usual mean ratio, for a hex the Verdict "shape" metric;
* Jacobian ratio ``JR = min_k det(A_k) / max_k det(A_k)`` (negative when a corner is inverted);
* an element is inverted when a corner has ``det(A_k) <= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converter.registration.elements import (
    ELEMENT_ORDER,
    FloatArray,
    IntArray,
    corner_matrices,
    gauss_rule,
    ideal_corner_inverses,
)


@dataclass(frozen=True)
class QualityReport:
    """Quality of a volumetric mesh. Per-element arrays are concatenated in ``ELEMENT_ORDER``."""

    eta: FloatArray
    eta_mean: float
    eta_min: float
    n_eta_lt_0_1: int
    jr: FloatArray
    jr_min: float
    n_inverted: int
    volume: float


def element_eta_jr(x: FloatArray, kind: str) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean ratio, Jacobian ratio and signed volume of elements ``x`` (E, n, 3) of type ``kind``."""
    a = corner_matrices(x, kind)
    s = a @ ideal_corner_inverses(kind)[None]
    det_a = np.linalg.det(a)
    det_s = np.linalg.det(s)
    fro = np.einsum("ekij,ekij->ek", s, s)
    with np.errstate(invalid="ignore", divide="ignore"):
        eta_k = np.where(det_s > 0, 3.0 * np.cbrt(np.maximum(det_s, 0.0)) ** 2 / np.maximum(fro, 1e-300), 0.0)
        mx = det_a.max(axis=1)
        jr = np.where(mx > 0, det_a.min(axis=1) / np.where(mx > 0, mx, 1.0), -1.0)
    eta = eta_k.min(axis=1)
    eta[(det_a <= 0).any(axis=1)] = 0.0
    return eta, jr, _volumes(x, kind)


def _tet_volume(a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray) -> FloatArray:
    return np.einsum("ei,ei->e", b - a, np.cross(c - a, d - a)) / 6.0


def _volumes(x: FloatArray, kind: str) -> FloatArray:
    """Signed volumes; exact for trilinear hexes and wedges (Gauss rule integrates det J exactly)."""
    if kind == "tet":
        return _tet_volume(x[:, 0], x[:, 1], x[:, 2], x[:, 3])
    if kind == "pyramid":
        return _tet_volume(x[:, 0], x[:, 1], x[:, 2], x[:, 4]) + _tet_volume(x[:, 0], x[:, 2], x[:, 3], x[:, 4])
    rule = gauss_rule(kind)
    jac = np.einsum("qak,eai->eqik", rule.dn, x)
    return np.linalg.det(jac) @ rule.weights


def mesh_quality(nodes: FloatArray, cells: dict[str, IntArray]) -> QualityReport:
    """Quality report of a mesh with ``nodes`` (N, 3) and ``cells`` {type: (E, n) indices}."""
    nodes = np.asarray(nodes, dtype=float)
    etas, jrs, vols = [], [], []
    for kind in ELEMENT_ORDER:
        conn = cells.get(kind)
        if conn is None or len(conn) == 0:
            continue
        e, j, v = element_eta_jr(nodes[np.asarray(conn)], kind)
        etas.append(e)
        jrs.append(j)
        vols.append(v)
    eta = np.concatenate(etas) if etas else np.zeros(0)
    jr = np.concatenate(jrs) if jrs else np.zeros(0)
    vol = float(np.concatenate(vols).sum()) if vols else 0.0
    return QualityReport(
        eta=eta,
        eta_mean=float(eta.mean()) if eta.size else float("nan"),
        eta_min=float(eta.min()) if eta.size else float("nan"),
        n_eta_lt_0_1=int((eta < 0.1).sum()),
        jr=jr,
        jr_min=float(jr.min()) if jr.size else float("nan"),
        n_inverted=int((jr <= 0).sum()),
        volume=vol,
    )
