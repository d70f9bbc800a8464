"""Shared fixtures: the template fragments are built once per test session (they read real files)."""

from __future__ import annotations

import pytest

@pytest.fixture(scope="session")
def jaw_hyoid():
    from converter.template.jaw_hyoid import build_jaw_hyoid

    return build_jaw_hyoid(with_tongue=True)


@pytest.fixture(scope="session")
def jaw_hyoid_tongue():
    from converter.template import build_template

    return build_template("jaw_hyoid_tongue")
