"""What the MJCF writer is told and what it reports: :class:`WriterOptions`, the timestep check,
:class:`ModelIndex` (serialised to ``model.json``) and the names it gives flex node bodies and sites.

Kept apart from :mod:`converter.mjcf.writer` so the writer's helpers (:mod:`converter.mjcf.soft`) and
the command line can use them without importing the whole writer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from converter.errors import InputError
from converter.mjcf import dof_order

VERTEX_SITE = "{part}_n{node}"  # the site of a flex vertex
VERTEX_BODY = "{part}_v{node}"  # the jointless flex vertex body
NODE_BODY = "{part}_s{node}"  # its parent, with the slides and the lumped mass

# Solver iteration cap when an always-active equality row (the TMJ guide) is present, so that every
# step is a Newton solve (1-3 iterations in every scenario; the same end postures to 1e-4 mm for caps
# 4-100). In MuJoCo 4.0.1 the cap also bounded the block-preconditioned CG that seeded Newton with
# qacc_smooth, which at the default 100 ran 100 unconverged iterations every step (~22 % of it); 4.1
# solves qacc_smooth by a direct Cholesky under Newton (changelog 4.1.0 item 13), so the cap now only
# stops a Newton solve that would not converge (counted by `frankmj simulate`).
NEWTON_ITERATIONS = 10


@dataclass
class WriterOptions:
    """Choices of the MJCF writer.

    ``soft_parts``: which soft parts to include (None = all in the template). ``elastic3d``: 1 for
    MuJoCo's Stable Neo-Hookean material (robust at large strain; not writable to XML, see
    :mod:`converter.mjcf.export`), 0 for Saint Venant-Kirchhoff. ``contacts``: frictionless
    tongue-maxilla/jaw contact through convex bone patches (:mod:`converter.mjcf.contacts`).
    ``iterations``: MuJoCo's solver iteration cap; None = :data:`NEWTON_ITERATIONS` when the model has
    the TMJ guide equality (so every step is a Newton solve), MuJoCo's default otherwise.
    ``dof_order``, ``dof_direction``: how the node bodies are ordered (:mod:`converter.mjcf.dof_order`;
    ``"file"`` keeps node-file order, as frankmj did before MuJoCo 4.1).
    """

    timestep: float = 0.005
    soft_parts: tuple[str, ...] | None = None
    elastic3d: int = 1
    vertex_radius: float = 0.0005
    include_disabled_muscles: bool = False
    contacts: bool = True
    iterations: int | None = None
    dof_order: str = "amd"
    dof_direction: str = "reversed"

    def __post_init__(self) -> None:
        self.timestep = check_timestep(self.timestep)
        if self.dof_order not in dof_order.ORDER_METHODS:
            raise InputError(f"dof order {self.dof_order!r}: choose from {', '.join(dof_order.ORDER_METHODS)}")
        if self.dof_direction not in dof_order.DIRECTIONS:
            raise InputError(f"dof direction {self.dof_direction!r}: choose from {', '.join(dof_order.DIRECTIONS)}")


MAX_TIMESTEP = 0.05  # s: beyond this the discrete step's damping swamps the dynamics (0.75 mm at 20 ms)
MIN_TIMESTEP = 1e-4  # s: 50x finer than the exported 5 ms; below it a run takes hours per simulated second


def check_timestep(dt: float, what: str = "timestep") -> float:
    """``dt`` in seconds if it is a usable MuJoCo step for these models, else :class:`InputError`.

    From :data:`MIN_TIMESTEP` to :data:`MAX_TIMESTEP`; values above 1 s are taken for milliseconds by
    mistake and named so.
    """
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number of seconds, got {dt!r}") from None
    if not np.isfinite(dt) or dt <= 0:
        raise InputError(f"{what} must be a positive number of seconds, got {dt}")
    if dt > MAX_TIMESTEP:
        hint = f" (is {dt:g} in milliseconds? frankmj uses seconds: {dt / 1000:g} s)" if dt >= 1 else ""
        raise InputError(f"{what} {dt:g} s is larger than {MAX_TIMESTEP} s{hint}")
    if dt < MIN_TIMESTEP:
        raise InputError(f"{what} {dt:g} s is smaller than {MIN_TIMESTEP:g} s (a run would take hours per simulated "
                         "second; models are written with 0.005 s)")
    return dt


@dataclass
class ModelIndex:
    """What the writer created, by template name (serialised to ``model.json``)."""

    bodies: dict[str, str] = field(default_factory=dict)
    flexes: dict[str, dict] = field(default_factory=dict)
    muscles: dict[str, dict] = field(default_factory=dict)
    exciters: dict[str, dict[str, float]] = field(default_factory=dict)
    markers: dict[str, str] = field(default_factory=dict)
    joints: dict[str, list[str]] = field(default_factory=dict)
    ligaments: dict[str, str] = field(default_factory=dict)
    tmj: dict = field(default_factory=dict)
    mass_damping: dict[str, float] = field(default_factory=dict)
    dof_order: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}
