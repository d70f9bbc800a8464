"""MuJoCo's warnings, each kind printed once per process on one line of stderr.

MuJoCo reports a warning the first time it occurs in an ``MjData`` (again after every reset), and
``dm_control`` installs a handler that logs every report through absl: an environment printed the
same flex-preconditioner warning on every episode. :func:`install` replaces whatever handler is set
(also dm_control's, which :mod:`converter.envs` imports) by one that prints each kind once.

MuJoCo 4's discrete integrator reports the ill-conditioned flex preconditioner on most steps of
soft-tissue models; it changes cost, not results (README, Speed), so it is explained once.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

#: The two warnings MuJoCo raises on most steps of a flex model under ``integrator="discrete"`` when
#: its block-preconditioned M + K solve (which only seeds the Newton solve) hits the iteration cap;
#: the second is the first reported as a singular inertia.
FLEX_PRECONDITIONER_WARNINGS = ("Flex stiffness is too ill-conditioned",
                                "Inertia matrix is too close to singular, or the effective-metric solve")

FLEX_LINE = ("frankmj: MuJoCo reports that the M+K solve seeding its Newton solve stopped under-converged (its "
             "'ill-conditioned flex stiffness' and 'inertia close to singular' warnings). Expected for soft-tissue "
             "models and harmless: the Newton solve still converges (README, Speed). Shown once.")


def once_handler() -> Callable[[str], None]:
    """A MuJoCo warning callback that prints each kind of warning once (its own ``seen`` set)."""
    seen: set[str] = set()

    def handler(message: str) -> None:
        text = message.strip()
        if text.startswith(FLEX_PRECONDITIONER_WARNINGS):
            key, line = "flex preconditioner", FLEX_LINE
        else:
            key = text.split(":")[0][:60]
            line = f"frankmj: MuJoCo warning (shown once): {text.split('. ')[0]}"
        if key not in seen:
            seen.add(key)
            print(line, file=sys.stderr)

    handler.frankmj_once = True  # type: ignore[attr-defined]
    return handler


def install() -> None:
    """Make MuJoCo's warning callback a :func:`once_handler` unless one is installed already."""
    import mujoco

    current = mujoco.get_mju_user_warning()
    if not getattr(current, "frankmj_once", False):
        mujoco.set_mju_user_warning(once_handler())
