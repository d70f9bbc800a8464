"""Exceptions raised by frankmj.

Every error a user can cause (bad files, missing data, wrong units) is a subclass of
:class:`FrankmjError`; the command line prints its message on one line and exits non-zero.
"""

from __future__ import annotations

import sys
from pathlib import Path


class FrankmjError(Exception):
    """Base class of every error frankmj raises on purpose."""


class DataError(FrankmjError):
    """The ArtiSynth library data cannot be found, downloaded or verified."""


class FormatError(FrankmjError):
    """A file does not follow its format. The message names the file and, where known, the line."""

    def __init__(self, path: str | Path, message: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class InputError(FrankmjError):
    """User input (a subject folder, a scenario file, a command-line value) is invalid."""


def print_warning(message: str) -> None:
    """One line ``frankmj: warning: ...`` on stderr (input problems frankmj works around)."""
    print(f"frankmj: warning: {message}".replace("\n", " "), file=sys.stderr)
