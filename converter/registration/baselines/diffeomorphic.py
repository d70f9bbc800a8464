"""Diffeomorphic FFD baseline (Rueckert et al. 2006), the thesis's comparison in §3.1.5.

A composite, coarse-to-fine *cubic* B-spline FFD driven by the same fixed-target correspondence
energy and smoothness energy as the SPFFD but without the shape-preserving energy; injectivity by
the Choi & Lee per-component bound (0.4 of the spacing) on every level's control displacements.
It reuses :func:`converter.registration.spffd.transfer` with :func:`spffd.diffeomorphic_config`.
"""

from __future__ import annotations

from converter.registration.correspondence import Pairs
from converter.registration.meshes import Component
from converter.registration.spffd import FfdResult, Monitor, StopFn, diffeomorphic_config, transfer
from converter.registration.timing import ProgressFn, no_progress


def diffeomorphic_ffd(
    components: list[Component],
    pairs: dict[str, Pairs],
    monitor: Monitor | None = None,
    stop: StopFn | None = None,
    progress: ProgressFn = no_progress,
    **overrides: object,
) -> FfdResult:
    """Run the diffeomorphic baseline; ``overrides`` change :class:`spffd.FfdConfig` fields."""
    return transfer(components, pairs, diffeomorphic_config(**overrides), monitor, stop, progress)
