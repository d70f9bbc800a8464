"""The two-step multi-structure registration of thesis §3.1.1 (Fig. 3.2).

1. :func:`establish_pairs` - register every reference component's surface to its target
   (:mod:`establishment`, eq. 3.1) and turn the result into fixed-target pairs (eq. 3.5): node ``c``
   of the RC surface to its established position ``t_c``, with the covariance of eq. 3.4 built from
   the target normal at the point of the target closest to ``t_c``. Landmarks become isotropic pairs.
2. :func:`register` - deformation transfer of all components with (SP)FFD (:mod:`spffd`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from converter.errors import InputError
from converter.registration.correspondence import Pairs, fixed_target_pairs, landmark_pairs
from converter.registration.elements import FloatArray
from converter.registration.establishment import EstablishmentConfig, EstablishmentResult, establish
from converter.registration.meshes import Component, Landmarks
from converter.registration.proximity import TriangleMeshIndex
from converter.registration.spffd import FfdConfig, FfdResult, Monitor, StopFn, transfer
from converter.registration.timing import ProgressFn, Timings, no_progress


@dataclass(frozen=True)
class RegistrationConfig:
    """Settings of both steps."""

    establishment: EstablishmentConfig = field(default_factory=EstablishmentConfig)
    ffd: FfdConfig = field(default_factory=FfdConfig)


@dataclass
class Established:
    """Step-1 outcome: fixed-target ``pairs`` per reference component (over its nodes) and the
    registered RC surfaces ``surfaces`` (node positions, m: surface nodes at their targets ``t_c``,
    non-surface nodes unchanged)."""

    pairs: dict[str, Pairs]
    surfaces: dict[str, FloatArray]
    results: dict[str, EstablishmentResult]
    length_scale: float
    timings: Timings


@dataclass
class RegistrationResult:
    """Deformed node positions per component (m) plus both steps' details."""

    positions: dict[str, FloatArray]
    established: Established
    ffd: FfdResult

    @property
    def timings(self) -> Timings:
        t = Timings()
        t.merge(self.established.timings)
        t.merge(self.ffd.timings)
        return t


def length_scale_of(components: list[Component]) -> float:
    """RMS radius (m) of the reference components' targets (or of all nodes): E_corr's unit length."""
    pts = [c.target.vertices for c in components if c.target is not None]
    if not pts:
        pts = [c.nodes for c in components]
    allp = np.concatenate(pts)
    return float(np.sqrt(np.mean(np.sum((allp - allp.mean(axis=0)) ** 2, axis=1))))


def establish_pairs(
    components: list[Component],
    config: EstablishmentConfig | None = None,
    length_scale: float | None = None,
    start: dict[str, FloatArray] | None = None,
    progress: ProgressFn = no_progress,
) -> Established:
    """Step 1 for every reference component (see module docstring)."""
    cfg = config or EstablishmentConfig()
    if not any(c.is_reference for c in components):
        raise InputError("no reference component: give at least one component a target surface or landmarks")
    ls = length_scale or length_scale_of(components)
    pairs: dict[str, Pairs] = {}
    surfaces: dict[str, FloatArray] = {}
    results: dict[str, EstablishmentResult] = {}
    timings = Timings()
    eps = cfg.correspondence.normal_variance
    for c in components:
        if not c.is_reference:
            continue
        nodes = np.array(start[c.name] if start and c.name in start else c.nodes, dtype=float)
        n = len(nodes)
        parts: list[Pairs] = []
        if c.target is not None:
            tri = c.surface_triangles
            used = np.unique(tri)
            local = np.full(n, -1)
            local[used] = np.arange(len(used))
            lm = None
            if c.landmarks is not None:
                inside = local[np.asarray(c.landmarks.indices)] >= 0
                lm = Landmarks(local[np.asarray(c.landmarks.indices)[inside]], np.asarray(c.landmarks.targets)[inside], c.landmarks.weight)
            res = establish(nodes[used], local[tri], c.target, ls, cfg, lm, c.name, progress)
            results[c.name] = res
            timings.merge(res.timings)
            with timings.measure("establish.pairs", -1, c.name):
                cp = TriangleMeshIndex(c.target.vertices, c.target.faces).query(res.positions)
                goal = cp.point if cfg.project_targets else res.positions
                parts.append(fixed_target_pairs(used, goal, cp.normal, n, eps, ls))
            nodes[used] = goal
        if c.landmarks is not None and len(c.landmarks.indices):
            per = 1.0 / (max(len(parts[0].targets) if parts else 1, 1) * ls**2)
            parts.append(landmark_pairs(c.landmarks, n, per))
        surfaces[c.name] = nodes
        pairs[c.name] = Pairs.concat(parts)
    return Established(pairs, surfaces, results, ls, timings)


def register(
    components: list[Component],
    config: RegistrationConfig | None = None,
    monitor: Monitor | None = None,
    stop: StopFn | None = None,
    progress: ProgressFn = no_progress,
    start: dict[str, FloatArray] | None = None,
) -> RegistrationResult:
    """Register all components: correspondence establishment, then deformation transfer.

    ``start`` optionally gives initial node positions (e.g. after a rigid alignment); the
    components' own ``nodes`` remain the shape references.
    """
    cfg = config or RegistrationConfig()
    est = establish_pairs(components, cfg.establishment, start=start, progress=progress)
    ffd = transfer(components, est.pairs, cfg.ffd, monitor, stop, progress, start=start)
    return RegistrationResult(ffd.positions, est, ffd)
