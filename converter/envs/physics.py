"""A dm_control ``Physics`` for frankmj model folders.

Loading (``source``):

* ``"mjb"``: ``model.mjb``, the compiled model exactly as ``export-mjcf`` wrote it (Stable Neo-Hookean
  flex material included; 0.05 s for the tongue model);
* ``"xml"``: :func:`converter.mjcf.export.load_model`, i.e. ``model.xml`` recompiled with the SNH
  material of ``model.json`` re-applied (0.4 s). MJCF rounds coordinates, so per-tet stiffnesses
  differ from the ``.mjb`` by up to ~1e-3 relative;
* ``"auto"`` (default): ``model.mjb`` when it exists and loads with this MuJoCo and matches
  ``model.json``'s nq/nv/nu, else ``"xml"``.

Never ``Physics.from_xml_path(model.xml)`` (silently the Saint Venant-Kirchhoff material: MJCF cannot
store SNH), nor PyMJCF (compiles flex models ~200x slower). Named indexing
(``physics.named.data.site_xpos['marker_lowerincisor']``, ``physics.named.data.qpos['jaw_hinge']``)
works on this Physics like on any other.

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

from converter.errors import FormatError, InputError

#: MuJoCo warnings that do not invalidate the state of a frankmj model (see the module docstring).
BENIGN_WARNINGS = (mujoco.mjtWarning.mjWARN_INERTIA,)

log = logging.getLogger(__name__)

SOURCES = ("auto", "mjb", "xml")


def load_compiled(folder: str | Path, source: str = "auto") -> mujoco.MjModel:
    """The compiled ``MjModel`` of a model folder from ``model.mjb`` or ``model.xml`` (module docstring)."""
    from converter.mjcf.export import fallback_to_xml, load_binary, load_index, load_model

    if source not in SOURCES:
        raise InputError(f"model source must be one of {', '.join(SOURCES)}, not {source!r}")
    folder = Path(folder)
    index = load_index(folder)
    mjb = folder / "model.mjb"
    if source == "mjb" and not mjb.is_file():
        raise InputError(f"{mjb}: missing (model_source 'mjb' needs the folder's compiled model)")
    if source in ("auto", "mjb") and mjb.is_file():
        model, problem = load_binary(mjb)
        if model is None:  # truncated, empty, or written by another MuJoCo version
            if source == "mjb":
                raise FormatError(mjb, f"cannot load ({problem})")
        else:
            sizes = (model.nq, model.nv, model.nu)
            if source == "mjb" or sizes == tuple(index.get(k, s) for k, s in zip(("nq", "nv", "nu"), sizes)):
                return model
            problem = "its nq, nv, nu differ from model.json"
        return fallback_to_xml(folder, mjb, problem)
    return load_model(folder)


class Physics(dm_mujoco.Physics):
    """``dm_control.mujoco.Physics`` that tolerates the benign flex-solver warning."""

    benign_warnings: int = 0

    @classmethod
    def from_folder(cls, folder: str | Path, timestep: float | None = None, source: str = "auto") -> "Physics":
        """Physics of a model folder written by ``frankmj export-mjcf`` (see the module docstring).

        ``timestep`` (s) overrides the model's physics time step (``model.opt.timestep``).
        """
        from converter.mjwarnings import install

        install()  # dm_control's handler logged MuJoCo's warnings again after every reset: once per process
        model = load_compiled(folder, source)
        if timestep is not None:
            from converter.mjcf.writer import check_timestep

            model.opt.timestep = check_timestep(timestep, "physics time step")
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
