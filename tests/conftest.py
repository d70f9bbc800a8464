"""Test configuration: point frankmj at the shared ArtiSynth library copy unless told otherwise."""

from __future__ import annotations

import os
from pathlib import Path

_SHARED = Path(__file__).resolve().parents[2] / "shared" / "artisynth_models"
if "FRANKMJ_ARTISYNTH_DIR" not in os.environ and _SHARED.is_dir():
    os.environ["FRANKMJ_ARTISYNTH_DIR"] = str(_SHARED)
os.environ.setdefault("MUJOCO_GL", "egl")


import json  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def oracle():
    """Load an independently derived table from the library copy's ``oracle/`` folder (tests only)."""

    def load(name: str):
        path = Path(os.environ.get("FRANKMJ_ARTISYNTH_DIR", "")) / "oracle" / name
        if not path.is_file():
            pytest.skip(f"oracle table {name} not available")
        return json.loads(path.read_text()) if name.endswith(".json") else path.read_text()

    return load


@pytest.fixture(scope="session")
def jaw_hyoid_folder(tmp_path_factory):
    """The jaw_hyoid template exported once per session (nu 28 Peck muscles, no flex; a few seconds)."""
    from converter.mjcf.export import write_model_folder
    from converter.template import build_template

    return write_model_folder(build_template("jaw_hyoid"), tmp_path_factory.mktemp("jh") / "model")
