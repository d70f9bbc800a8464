"""Readers for node attachment lists.

``.attach`` (ArtiSynth ModelTemplate; same layout for ``.femAttach``)::

    # comment
    <BodyName> <count> i1 i2 ... i_count [end]
    <OtherBody> <count> ...

Tokens may be spread over any number of lines; ``#`` starts a comment. The indices are returned
**as stored**, which for ModelTemplate files means 0-based positions in the FEM's node list. If
``<BodyName>`` is not a rigid body of the model (or is ``fix``) ModelTemplate simply fixes the nodes;
that interpretation is left to the caller.

Plain index lists (``jawTongue/geometry/jawAttachmentsStephanie.txt``,
``face/geometry/face_jaw_attachments.txt``, ``*.nodenum``...): whitespace-separated integers,
returned **as stored, with no base conversion**; the caller must know the base (the jaw/hyoid
tongue lists and ``face_jaw_attachments.txt`` are 0-based node indices, the face ``*.nodenum`` files
hold 1-based ANSYS node ids; see the NOTES).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from converter.errors import FormatError
from converter.io._text import read_lines, strip_comment

__all__ = ["AttachBlock", "read_attach", "read_index_list"]

_INT = re.compile(r"[-+]?\d+")


@dataclass
class AttachBlock:
    """One block of a ``.attach`` file: the body name and its node indices (as stored, 0-based)."""

    body: str
    indices: np.ndarray


def _tokens(path: str | Path) -> list[tuple[str, int]]:
    out = []
    for lineno, text in enumerate(read_lines(path), start=1):
        for tok in strip_comment(text, "#").split():
            out.append((tok, lineno))
    return out


def read_attach(path: str | Path) -> list[AttachBlock]:
    """Read a ModelTemplate ``.attach`` / ``.femAttach`` file: the blocks in file order.

    Raises:
        FormatError: a block without a count, a non-integer or negative index, fewer indices than
            the count, a body name that looks like a number, or no blocks at all.
    """
    toks = _tokens(path)
    blocks: list[AttachBlock] = []
    i = 0
    while i < len(toks):
        name, line = toks[i]
        if name.lower() == "end":  # a stray terminator between blocks
            i += 1
            continue
        if _INT.fullmatch(name):
            raise FormatError(path, f"expected a body name, got the number {name!r} "
                              "(more indices than the block's count?)", line=line)
        if i + 1 >= len(toks):
            raise FormatError(path, f"block '{name}' has no node count", line=line)
        count_tok, count_line = toks[i + 1]
        if not re.fullmatch(r"\d+", count_tok):
            raise FormatError(path, f"block '{name}': expected a node count, got {count_tok!r}", line=count_line)
        count = int(count_tok)
        vals = toks[i + 2 : i + 2 + count]
        for tok, tline in vals:
            if not re.fullmatch(r"\d+", tok):
                what = "non-integer" if not _INT.fullmatch(tok) else "negative"
                raise FormatError(path, f"block '{name}': {what} node index {tok!r}", line=tline)
        if len(vals) < count:
            last = toks[-1][1]
            raise FormatError(path, f"block '{name}' announces {count} indices but only {len(vals)} follow",
                              line=last)
        blocks.append(AttachBlock(name, np.asarray([int(t) for t, _ in vals], dtype=np.int64)))
        i += 2 + count
        if i < len(toks) and toks[i][0].lower() == "end":
            i += 1
    if not blocks:
        raise FormatError(path, "no attachment blocks in file")
    return blocks


def read_index_list(path: str | Path) -> np.ndarray:
    """Read a whitespace-separated list of integers (any line layout, ``#`` comments allowed).

    Returns the values **as stored** (int64, file order, duplicates kept, no base conversion).

    Raises:
        FormatError: a token is not an integer, or the file holds no integers.
    """
    toks = _tokens(path)
    for tok, line in toks:
        if not _INT.fullmatch(tok):
            raise FormatError(path, f"non-integer value {tok!r} in index list", line=line)
    if not toks:
        raise FormatError(path, "empty index list")
    return np.asarray([int(t) for t, _ in toks], dtype=np.int64)
