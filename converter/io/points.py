"""Readers for plain point lists and 4x4 rigid transforms.

Point lists: one point per line, ``x y z`` separated by blanks (``jawTongue/geometry/ubcmarkers.txt``,
96 rows, metres; the tongue posture files such as ``tongue_rest_il01.txt``, 948 rows, mm, except
``tongue_posture_jawOpen_a.txt`` which is in m). Values are returned in the **file's units**.

Transforms: 16 numbers, row-major 4x4 with the translation in the 4th column, optionally wrapped in
``[ ... ]`` as ArtiSynth writes a ``RigidTransform3d`` (``jawTongue/geometry/XBadinJawToSymmetric.txt``,
whose translation is in mm). The matrix is returned as stored; units of the translation are the
file's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from converter.errors import FormatError
from converter.io._text import read_lines, split_numbers, strip_comment

__all__ = ["read_points", "read_transform"]


def read_points(path: str | Path, expected_rows: int | None = None) -> np.ndarray:
    """Read ``x y z`` rows into an (N, 3) float64 array (file units; blank and ``#`` lines skipped).

    Raises:
        FormatError: a row does not have exactly 3 numbers, a value is non-numeric / NaN / infinite,
            the file is empty, or ``expected_rows`` is given and the row count differs.
    """
    rows: list[list[float]] = []
    last = 0
    for lineno, text in enumerate(read_lines(path), start=1):
        body = strip_comment(text, "#").strip()
        if not body:
            continue
        vals = split_numbers(body, path, lineno, what="coordinate")
        if len(vals) != 3:
            raise FormatError(path, f"expected 3 numbers 'x y z', got {len(vals)}", line=lineno)
        rows.append(vals)
        last = lineno
    if not rows:
        raise FormatError(path, "no points in file")
    if expected_rows is not None and len(rows) != expected_rows:
        raise FormatError(path, f"expected {expected_rows} points, file has {len(rows)}", line=last)
    return np.asarray(rows, dtype=np.float64)


def read_transform(path: str | Path, rot_tol: float = 1e-6) -> np.ndarray:
    """Read a rigid 4x4 transform (row-major, translation in column 4) as a (4, 4) float64 array.

    Checks that the last row is ``0 0 0 1`` and that the upper-left 3x3 block is a rotation:
    ``max |R^T R - I| <= rot_tol`` and ``det R > 0``.

    Raises:
        FormatError: not exactly 16 numbers, non-numeric / NaN values, a last row other than
            ``0 0 0 1``, or a 3x3 block that is not a proper rotation within ``rot_tol``.
    """
    vals: list[float] = []
    first_line = None
    for lineno, text in enumerate(read_lines(path), start=1):
        body = strip_comment(text, "#").replace("[", " ").replace("]", " ").strip()
        if not body:
            continue
        first_line = first_line or lineno
        vals.extend(split_numbers(body, path, lineno, what="matrix entry"))
    if len(vals) != 16:
        raise FormatError(path, f"expected 16 numbers (a 4x4 matrix), got {len(vals)}", line=first_line)
    m = np.asarray(vals, dtype=np.float64).reshape(4, 4)
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-12):
        raise FormatError(path, f"last row must be 0 0 0 1, got {' '.join(f'{v:g}' for v in m[3])}")
    r = m[:3, :3]
    err = float(np.max(np.abs(r.T @ r - np.eye(3))))
    if err > rot_tol:
        raise FormatError(path, f"3x3 block is not a rotation: max |R^T R - I| = {err:.3g} > {rot_tol:g}")
    if np.linalg.det(r) <= 0:
        raise FormatError(path, "3x3 block is a reflection (det R < 0), not a rotation")
    return m
