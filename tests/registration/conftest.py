import os

import pytest


@pytest.fixture(scope="session")
def artisynth() -> None:
    """Skip tests that need the ArtiSynth library when no local copy is configured."""
    if not os.environ.get("FRANKMJ_ARTISYNTH_DIR"):
        pytest.skip("FRANKMJ_ARTISYNTH_DIR not set")
