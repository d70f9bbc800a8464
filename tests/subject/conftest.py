"""Shared fixtures of the subject-pipeline tests (the small jaw-hyoid template, built once)."""

from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session")
def jaw_hyoid():
    if not os.environ.get("FRANKMJ_ARTISYNTH_DIR"):
        pytest.skip("FRANKMJ_ARTISYNTH_DIR not set")
    from converter.template import build_template

    return build_template("jaw_hyoid")


@pytest.fixture(scope="session")
def jaw_hyoid_parts(jaw_hyoid):
    from converter.subject.parts import template_parts

    return template_parts(jaw_hyoid)


@pytest.fixture(scope="session")
def artisynth_dir() -> None:
    if not os.environ.get("FRANKMJ_ARTISYNTH_DIR"):
        pytest.skip("FRANKMJ_ARTISYNTH_DIR not set")
