"""Reader for AmiraMesh ASCII landmark sets (``.landmarkAscii``).

Layout::

    # AmiraMesh 3D ASCII 2.0
    define Markers N
    Parameters { NumSets K, ContentType "LandmarkSet" }
    Markers { float[3] Coordinates } @1
    Markers2 { float[3] Coordinates } @2      (one declaration per set)
    # Data section follows
    @1
    x y z          (N lines)
    @2
    ...

Returns one (N, 3) array per set, in set order ``@1..@K``, coordinates in the **file's units** (the
dynjaw landmarks are in cm, the palate ones in mm); nothing is scaled. For multi-set files
(``fiberDefinedAcrossSets`` in the VKH models) fibre ``j`` is ``sets[0][j] -> sets[1][j] -> ...``.
Unlike ArtiSynth's ``AmiraLandmarkReader.readSets``, points at exactly (0, 0, 0) are kept.

Known quirk: ``palate/landmarks_v4/LM_palatopharyngeus_{L,R}.landmarkAscii`` declare 23 / 22
markers but hold 17 / 16 rows (ArtiSynth reads to the end of the data, ignoring N). Pass
``check_count=False`` to accept fewer rows than declared.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from converter.errors import FormatError
from converter.io._text import read_lines, split_numbers

__all__ = ["read_landmarks"]

_DEFINE_RE = re.compile(r"^\s*define\s+Markers\s+(\S+)\s*$")
_NUMSETS_RE = re.compile(r"\bNumSets\s+([^,\s}]+)")
_AT_RE = re.compile(r"^\s*@(\d+)\s*$")


def read_landmarks(path: str | Path, check_count: bool = True) -> list[np.ndarray]:
    """Read an Amira ``.landmarkAscii`` file: one (N, 3) float array per set, file units.

    Args:
        path: the file.
        check_count: require every set to have exactly the declared ``define Markers N`` rows
            (default). With ``False`` a set may have fewer rows (never more).

    Raises:
        FormatError: missing ``AmiraMesh`` header or ``define Markers``, a data row that is not
            three numbers (or is NaN), a set with the wrong number of rows, a missing or repeated
            ``@k`` block, or a number of blocks different from ``NumSets``.
    """
    lines = read_lines(path)
    if not lines or not lines[0].lstrip().startswith("# AmiraMesh"):
        raise FormatError(path, "not an AmiraMesh file (first line must start with '# AmiraMesh')", line=1)
    n_markers: int | None = None
    n_sets = 1
    header_end = None
    for lineno, text in enumerate(lines, start=1):
        if _AT_RE.match(text) and n_markers is not None:
            header_end = lineno
            break
        m = _DEFINE_RE.match(text)
        if m:
            if not m.group(1).isdigit():
                raise FormatError(path, f"marker count {m.group(1)!r} is not an integer", line=lineno)
            n_markers = int(m.group(1))
            continue
        m = _NUMSETS_RE.search(text)
        if m:
            if not m.group(1).isdigit():
                raise FormatError(path, f"NumSets {m.group(1)!r} is not an integer", line=lineno)
            n_sets = int(m.group(1))
    if n_markers is None:
        raise FormatError(path, "no 'define Markers N' line")
    if header_end is None:
        if n_markers == 0:
            return [np.zeros((0, 3)) for _ in range(n_sets)]
        raise FormatError(path, "no data section ('@1' line) found")

    blocks: dict[int, tuple[int, list[list[float]]]] = {}
    current: int | None = None
    for lineno in range(header_end, len(lines) + 1):
        text = lines[lineno - 1]
        m = _AT_RE.match(text)
        if m:
            current = int(m.group(1))
            if current in blocks:
                raise FormatError(path, f"data block @{current} appears twice", line=lineno)
            blocks[current] = (lineno, [])
            continue
        body = text.split("#", 1)[0].strip()
        if not body:
            continue
        vals = split_numbers(body, path, lineno, what="coordinate")
        if len(vals) != 3:
            raise FormatError(path, f"expected 'x y z', got {len(vals)} numbers", line=lineno)
        assert current is not None
        blocks[current][1].append(vals)

    if sorted(blocks) != list(range(1, n_sets + 1)):
        found = ", ".join(f"@{k}" for k in sorted(blocks))
        raise FormatError(path, f"NumSets is {n_sets} but the data blocks are {found}")
    out: list[np.ndarray] = []
    for k in range(1, n_sets + 1):
        lineno, rows = blocks[k]
        n = len(rows)
        if n > n_markers or (check_count and n != n_markers):
            raise FormatError(path, f"set @{k} has {n} points but 'define Markers' says {n_markers}", line=lineno)
        out.append(np.asarray(rows, dtype=np.float64).reshape(n, 3))
    return out
