"""Reader for ArtiSynth ``MuscleExciter`` text files (``tongue3d/exciters/*.art``).

Format: a class-name line, then ``[ targets=[ ... ] name="..." ]``. Each target ``b/K/e/J`` is element
descriptor J (0-based, in ``CreateMuscles.mac`` order) of bundle K (0-based, bundle order of the
macro); ``b/K/f/J`` is fibre segment J of bundle K. Gains are 1 in the library's files.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from converter.errors import FormatError

_TARGET = re.compile(r"^b/(\d+)/([ef])/(\d+)$")
_NAME = re.compile(r'name\s*=\s*"([^"]*)"')


@dataclass(frozen=True)
class ExciterTarget:
    """One target: ``kind`` is "element" or "fibre"; ``index`` is 0-based within bundle ``bundle``."""

    bundle: int
    kind: str
    index: int


@dataclass(frozen=True)
class ExciterFile:
    name: str
    targets: tuple[ExciterTarget, ...]


def read_art_exciter(path: str | Path) -> ExciterFile:
    """Read one ``.art`` MuscleExciter file."""
    lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()
    targets: list[ExciterTarget] = []
    name = None
    in_targets = False
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if lineno == 1 and "MuscleExciter" not in line:
            raise FormatError(path, f"expected an ArtiSynth MuscleExciter class line, got {line!r}", lineno)
        if "targets=[" in line:
            in_targets = True
            continue
        if (m := _NAME.search(line)) is not None:
            name = m.group(1)
        if in_targets:
            if line.startswith("]"):
                in_targets = False
                continue
            m = _TARGET.match(line)
            if m is None:
                raise FormatError(path, f"unrecognised exciter target {line!r} (expected b/K/e/J or b/K/f/J)", lineno)
            kind = "element" if m.group(2) == "e" else "fibre"
            targets.append(ExciterTarget(int(m.group(1)), kind, int(m.group(3))))
    if name is None:
        raise FormatError(path, 'no name="..." field')
    if in_targets:
        raise FormatError(path, "unterminated targets=[ list")
    return ExciterFile(name, tuple(targets))
