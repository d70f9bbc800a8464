"""Tissue-point tracks (e.g. HARP / E-IDEA on tagged MRI, thesis §5.2.2): points followed through frames.

File formats (coordinates in the motion's units, scanner frame; frames by their number as in
``motion.toml``, see ``[frames] first``):

* **CSV**: one row per point and frame, ``id, frame, x, y, z`` (commas, semicolons or whitespace;
  an optional header line; ``#`` starts a comment).
* **NPZ**: arrays ``id`` (N,) and ``frame`` (N,) of integers and either ``xyz`` (N, 3) or ``x``,
  ``y``, ``z`` (N,) each.

A point may be missing from some frames (a tag that faded, a point out of the slice); it then has
no row for that frame. Refused, one line naming the file (and the row of a CSV): a row with the
wrong number of columns or non-numeric values, a non-integer id or frame, a frame number that is
not a frame of the motion, NaN or infinite coordinates, and two rows for the same (id, frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from converter.errors import InputError

FloatArray = np.ndarray
IntArray = np.ndarray
BoolArray = np.ndarray


@dataclass(frozen=True)
class PointTracks:
    """Points ``ids`` (P,) through frames numbered ``frames`` (F,): ``positions`` (P, F, 3) m
    (scanner frame; NaN where the point is missing) and ``mask`` (P, F), true where it is seen."""

    ids: IntArray
    frames: IntArray
    positions: FloatArray
    mask: BoolArray
    source: str = ""

    @property
    def n_points(self) -> int:
        return len(self.ids)

    def displacements(self, reference: int = 0) -> tuple[FloatArray, BoolArray]:
        """(P, F, 3) displacements (m) from frame index ``reference`` and their mask (seen in both)."""
        d = self.positions - self.positions[:, reference : reference + 1]
        return d, self.mask & self.mask[:, reference : reference + 1]


def _rows_csv(path: Path) -> tuple[FloatArray, list[int]]:
    """(N, 5) numbers and the file line of each row."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the tracks file ({exc})") from None
    rows: list[list[float]] = []
    lines: list[int] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        cols = [c.strip() for c in s.replace(";", ",").split(",")] if ("," in s or ";" in s) else s.split()
        if len(cols) != 5:
            raise InputError(f"{path}:{lineno}: expected 5 columns (id, frame, x, y, z), got {len(cols)}")
        try:
            rows.append([float(c) for c in cols])
        except ValueError:
            if not rows and not any(c.replace(".", "", 1).lstrip("+-").isdigit() for c in cols[:2]):
                continue  # a header line
            raise InputError(f"{path}:{lineno}: non-numeric value in {s!r}") from None
        lines.append(lineno)
    if not rows:
        raise InputError(f"{path}: the tracks file has no rows")
    return np.asarray(rows, float), lines


def _rows_npz(path: Path) -> tuple[FloatArray, list[int]]:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable .npz file ({exc})") from None
    if "xyz" in arrays:
        xyz = arrays["xyz"]
    elif {"x", "y", "z"} <= set(arrays):
        xyz = np.column_stack([arrays["x"], arrays["y"], arrays["z"]])
    else:
        raise InputError(f"{path}: needs arrays id, frame and xyz (or x, y, z); has {sorted(arrays)}")
    for key in ("id", "frame"):
        if key not in arrays:
            raise InputError(f"{path}: needs arrays id, frame and xyz (or x, y, z); has {sorted(arrays)}")
    ids, frames = arrays["id"].ravel(), arrays["frame"].ravel()
    if xyz.ndim != 2 or xyz.shape[1] != 3 or not len(ids) == len(frames) == len(xyz):
        raise InputError(f"{path}: id {ids.shape}, frame {frames.shape} and xyz {xyz.shape} must have one row per sample")
    try:
        rows = np.column_stack([ids, frames, xyz]).astype(float)
    except (TypeError, ValueError):
        raise InputError(f"{path}: id, frame and coordinates must be numbers") from None
    if not len(rows):
        raise InputError(f"{path}: the tracks file has no rows")
    return rows, list(range(len(rows)))


def load_tracks(path: str | Path, frame_numbers: IntArray, metres: float) -> PointTracks:
    """Read and check a tracks file (module docstring) for a motion whose frames are numbered
    ``frame_numbers`` (F,); coordinates are multiplied by ``metres`` (metres per file unit)."""
    path = Path(path)
    rows, lines = _rows_npz(path) if path.suffix.lower() == ".npz" else _rows_csv(path)
    where = (lambda i: f"{path}:{lines[i]}") if path.suffix.lower() != ".npz" else (lambda i: f"{path}: row {i}")
    for col, name in ((0, "point id"), (1, "frame")):
        bad = np.flatnonzero(~np.isfinite(rows[:, col]) | (rows[:, col] != np.round(rows[:, col])))
        if len(bad):
            raise InputError(f"{where(bad[0])}: {name} {float(rows[bad[0], col]):g} is not an integer")
    bad = np.flatnonzero(~np.isfinite(rows[:, 2:]).all(axis=1))
    if len(bad):
        raise InputError(f"{where(bad[0])}: NaN or infinite coordinate")
    ids, frames = rows[:, 0].astype(np.int64), rows[:, 1].astype(np.int64)
    numbers = np.asarray(frame_numbers, np.int64)
    column = np.searchsorted(numbers, frames)
    outside = np.flatnonzero((column >= len(numbers)) | (numbers[np.minimum(column, len(numbers) - 1)] != frames))
    if len(outside):
        raise InputError(f"{where(outside[0])}: frame {frames[outside[0]]} is not a frame of the motion "
                         f"(frames {numbers[0]}..{numbers[-1]})")
    unique_ids, point = np.unique(ids, return_inverse=True)
    key = point * len(numbers) + column
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[order][1:] == key[order][:-1])
    if len(same):
        a, b = order[same[0]], order[same[0] + 1]
        raise InputError(f"{where(b)}: duplicate row: point {ids[b]} in frame {frames[b]} is also given at "
                         f"{'line ' + str(lines[a]) if path.suffix.lower() != '.npz' else 'row ' + str(a)}")
    positions = np.full((len(unique_ids), len(numbers), 3), np.nan)
    positions[point, column] = rows[:, 2:] * metres
    mask = np.zeros((len(unique_ids), len(numbers)), bool)
    mask[point, column] = True
    return PointTracks(unique_ids, numbers, positions, mask, str(path))
