"""Fixtures for the reader tests: real library files (skipped when absent) and the oracle tables.

No ``__init__.py`` here on purpose: a package named ``io`` would shadow the standard library.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import pytest

from converter.data import fetch, local_root
from converter.errors import DataError


@pytest.fixture(scope="session")
def data() -> Callable[[str], Path]:
    """``data("tongue3d/geometry/tongue.node")`` -> hash-verified local path, or skip the test."""

    def get(path: str) -> Path:
        try:
            return fetch(path)
        except DataError as exc:
            pytest.skip(f"ArtiSynth data unavailable: {exc}")

    return get


@pytest.fixture(scope="session")
def oracle() -> Callable[[str], Any]:
    """``oracle("tongue_muscles.json")`` -> the parsed table from the library copy's oracle/ folder."""

    def get(name: str) -> Any:
        root = local_root()
        path = None if root is None else root / "oracle" / name
        if path is None or not path.is_file():
            pytest.skip(f"oracle table {name} needs FRANKMJ_ARTISYNTH_DIR with the oracle folder")
        return json.loads(path.read_text()) if name.endswith(".json") else path.read_text()

    return get


def _check_error(exc_info: pytest.ExceptionInfo, path: Path, line: int | None, *words: str) -> None:
    err = exc_info.value
    msg = str(err)
    assert str(path) in msg, msg
    if line is not None:
        assert err.line == line, msg
        assert f"{path}:{line}:" in msg, msg
    for w in words:
        assert w in msg, msg


@pytest.fixture(scope="session")
def check_error() -> Callable[..., None]:
    """``check_error(exc_info, path, line, *words)``: the FormatError names the file, the line (when
    not None) and contains every word."""
    return _check_error
