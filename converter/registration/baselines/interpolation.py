"""Volumetric interpolation of a surface displacement field to the other nodes (used by MMRep and
the surface-only peers): thin-plate-spline RBF with a linear polynomial (exact at the surface)."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import RBFInterpolator

from converter.registration.elements import FloatArray


def interpolate_displacement(points: FloatArray, displacement: FloatArray, query: FloatArray, max_points: int = 3000, seed: int = 0) -> FloatArray:
    """Displacements (Q, 3) at ``query`` from known ``displacement`` (N, 3) at ``points`` (m).

    At most ``max_points`` (a seeded subset) drive the interpolant.
    """
    if len(points) > max_points:
        idx = np.sort(np.random.default_rng(seed).choice(len(points), max_points, replace=False))
        points, displacement = points[idx], displacement[idx]
    rbf = RBFInterpolator(points, displacement, kernel="thin_plate_spline", degree=1, smoothing=0.0)
    return rbf(query)
