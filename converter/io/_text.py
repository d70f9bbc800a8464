"""Small text-parsing helpers shared by the readers (private).

Every helper raises :class:`converter.errors.FormatError` naming the file and the 1-based line,
never a bare ``ValueError``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from converter.errors import FormatError

# One Fortran/Java style real number: 1, -1., .5, 1.5E-06, 1.5D+02, 1e3.
_NUM = r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eEdD][-+]?\d+)?"
NUMBER_RE = re.compile(_NUM)
_ONE_NUMBER_RE = re.compile(rf"(?:{_NUM}|[-+]?(?:nan|inf|infinity))", re.IGNORECASE)
_RUN_RE = re.compile(rf"(?:{_NUM})+")
_INT_RE = re.compile(r"[-+]?\d+")


def read_lines(path: str | Path) -> list[str]:
    """Return the lines of a text file without line terminators (LF, CRLF or CR).

    Bytes that are not UTF-8 (the ICP macros contain Latin-1 accents in comments) are decoded as
    Latin-1, so reading never fails on encoding.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise FormatError(p, f"cannot read file: {exc.strerror or exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text.splitlines()


def _to_float(tok: str) -> float:
    return float(tok.replace("d", "e").replace("D", "e"))


def split_numbers(text: str, path: str | Path, line: int, what: str = "value") -> list[float]:
    """Parse the real numbers of one line.

    Tokens are separated by whitespace; a token that is several numbers run together without a
    separator (Fortran fixed width, ``0.57E-01-0.40E-02``) is split with a regex. Raises
    :class:`FormatError` for a token that is not numeric and for NaN or infinite values.
    """
    out: list[float] = []
    for tok in text.split():
        if _ONE_NUMBER_RE.fullmatch(tok):
            out.append(_to_float(tok))
        elif _RUN_RE.fullmatch(tok):
            out.extend(_to_float(m) for m in NUMBER_RE.findall(tok))
        else:
            raise FormatError(path, f"non-numeric {what} {tok!r}", line=line)
    for v in out:
        if math.isnan(v):
            raise FormatError(path, f"NaN {what}", line=line)
        if math.isinf(v):
            raise FormatError(path, f"infinite {what}", line=line)
    return out


def parse_int(tok: str, path: str | Path, line: int, what: str = "integer") -> int:
    """Parse one integer token (no sign other than ``-``/``+``, no decimals)."""
    tok = tok.strip()
    if not _INT_RE.fullmatch(tok):
        raise FormatError(path, f"expected an integer {what}, got {tok!r}", line=line)
    return int(tok)


def split_ints(text: str, path: str | Path, line: int, what: str = "integer") -> list[int]:
    """Parse the whitespace-separated integers of one line."""
    return [parse_int(t, path, line, what) for t in text.split()]


def strip_comment(text: str, chars: str) -> str:
    """Remove everything from the first comment character in ``chars`` onwards."""
    cut = len(text)
    for c in chars:
        i = text.find(c)
        if i >= 0:
            cut = min(cut, i)
    return text[:cut]
