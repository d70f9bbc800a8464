"""A jaw-hyoid-tongue model folder exported once per session (about 5 s)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def jht_template():
    from converter.template import build_template

    return build_template("jaw_hyoid_tongue")


@pytest.fixture(scope="session")
def jht_folder(jht_template, tmp_path_factory):
    from converter.mjcf.export import write_model_folder

    return write_model_folder(jht_template, tmp_path_factory.mktemp("models") / "jht")
