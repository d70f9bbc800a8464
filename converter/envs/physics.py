"""A dm_control ``Physics`` for frankmj model folders.

Loading: the Physics is built from the compiled model of :func:`converter.mjcf.export.load_model`
(``model.xml`` with the Stable Neo-Hookean flex material of ``model.json`` re-applied), wrapped with
``dm_control.mujoco.wrapper.MjModel``. ``Physics.from_xml_path(model.xml)`` would silently give the
Saint Venant-Kirchhoff material (MJCF cannot store SNH) and PyMJCF compiles flex models ~200x slower,
so neither is used. Named indexing (``physics.named.data.site_xpos['marker_lowerincisor']``,
``physics.named.data.qpos['jaw_hinge']``) works on this Physics like on any other.

Warnings: MuJoCo 4's flex solver raises ``mjWARN_INERTIA`` ("flex stiffness too ill-conditioned for
the effective-metric block preconditioner") on most steps of the tongue model; it changes positions
by < 1e-7 mm (reference notes). dm_control would turn it into a ``PhysicsError`` on every step, so
this Physics counts it in :attr:`Physics.benign_warnings` instead. Every other MuJoCo warning (bad
qpos/qvel/qacc, contact or constraint overflow) still raises ``PhysicsError``.
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control

#: MuJoCo warnings that do not invalidate the state of a frankmj model (see the module docstring).
BENIGN_WARNINGS = (mujoco.mjtWarning.mjWARN_INERTIA,)

log = logging.getLogger(__name__)


class Physics(dm_mujoco.Physics):
    """``dm_control.mujoco.Physics`` that tolerates the benign flex-solver warning."""

    benign_warnings: int = 0

    @classmethod
    def from_folder(cls, folder: str | Path, timestep: float | None = None) -> "Physics":
        """Physics of a model folder written by ``frankmj export-mjcf`` (SNH material re-applied).

        ``timestep`` (s) overrides the model's physics time step (``model.opt.timestep``).
        """
        from converter.mjcf.export import load_model

        model = load_model(folder)
        if timestep is not None:
            model.opt.timestep = float(timestep)
        return cls.from_model(wrapper.MjModel(model))

    @contextlib.contextmanager
    def check_invalid_state(self):  # noqa: D401 - dm_control's signature
        """Like dm_control's, but :data:`BENIGN_WARNINGS` are counted instead of raising."""
        before = np.array(self._warnings)  # pylint: disable=access-member-before-definition
        yield
        new = np.asarray(self._warnings) > before
        benign = [int(w) for w in BENIGN_WARNINGS]
        self.benign_warnings += int(new[benign].sum())
        new[benign] = False
        if new.any():
            names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(new)]
            message = f"Physics state is invalid. Warning(s) raised: {', '.join(names)}"
            if self._warnings_cause_exception:
                raise control.PhysicsError(message)
            log.warning(message)
