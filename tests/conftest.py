"""Test configuration: point frankmj at the shared ArtiSynth library copy unless told otherwise."""

from __future__ import annotations

import os
from pathlib import Path

_SHARED = Path(__file__).resolve().parents[2] / "shared" / "artisynth_models"
if "FRANKMJ_ARTISYNTH_DIR" not in os.environ and _SHARED.is_dir():
    os.environ["FRANKMJ_ARTISYNTH_DIR"] = str(_SHARED)
os.environ.setdefault("MUJOCO_GL", "egl")
