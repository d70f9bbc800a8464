"""Marker trajectory files: what the ``track`` task follows.

Format (``.npz``, SI units)::

    names      (M,)       str    marker names: model.json markers (``lowerincisor``), flex nodes
                                 (``tongue:869``) or MuJoCo site names (``tongue_n869``)
    time       (T,)       float  s, strictly increasing
    positions  (T, M, 3)  float  m, world (Badin) frame
    weights    (M,)       float  optional per-marker weights of the error (default 1); ``parts`` ignored

This is the target format of ``frankmj track`` (:mod:`converter.inverse.targets`, which uses site
names), so its ``targets.npz`` files are valid here.

The ``trajectory.npz`` that ``frankmj simulate`` writes (``site_names``, ``time``,
``marker_positions`` (T, nsite, 3)) is read too; pass the markers to keep.
Between samples positions are interpolated linearly; outside, they are held at the end values.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from converter.errors import InputError
from converter.inverse.targets import interpolate_held


@dataclass(frozen=True)
class MarkerTrajectory:
    """Target marker positions over time (m, s)."""

    names: tuple[str, ...]
    time: np.ndarray       # (T,)
    positions: np.ndarray  # (T, M, 3)
    weights: np.ndarray | None = None  # (M,), default ones

    def __post_init__(self) -> None:
        t, p = np.asarray(self.time, float), np.asarray(self.positions, float)
        w = np.ones(len(self.names)) if self.weights is None else np.asarray(self.weights, float)
        if w.shape != (len(self.names),) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise InputError(f"trajectory: weights must be {len(self.names)} non-negative numbers, not all 0")
        object.__setattr__(self, "weights", w)
        if t.ndim != 1 or t.size == 0 or p.shape != (t.size, len(self.names), 3):
            raise InputError(f"trajectory: need time (T,) and positions (T, {len(self.names)}, 3); "
                             f"got {t.shape} and {p.shape}")
        if t.size > 1 and not (np.diff(t) > 0).all():
            raise InputError("trajectory: time must be strictly increasing")
        if not (np.isfinite(t).all() and np.isfinite(p).all()):
            raise InputError("trajectory: time and positions must be finite")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "positions", p)

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    def at(self, t: float) -> np.ndarray:
        """(M, 3) positions at time ``t`` (s): linear interpolation, held outside the samples."""
        return interpolate_held(self.time, self.positions, t)

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, names=np.array(self.names), time=self.time, positions=self.positions,
                            weights=self.weights)


def load_trajectory(path: str | Path, markers: list[str] | tuple[str, ...] | None = None) -> MarkerTrajectory:
    """Read a trajectory file (either format above); ``markers`` selects (and orders) markers."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: trajectory file not found")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a .npz trajectory ({exc})") from None
    with data:
        keys = set(data.files)
        weights = np.asarray(data["weights"], float) if "weights" in keys else None
        if {"names", "time", "positions"} <= keys:
            names, time, pos = [str(n) for n in data["names"]], data["time"], data["positions"]
        elif {"site_names", "time", "marker_positions"} <= keys:  # frankmj simulate output
            names, time, pos = [str(n) for n in data["site_names"]], data["time"], data["marker_positions"]
            if markers is None:
                raise InputError(f"{path}: a 'frankmj simulate' trajectory holds every site; choose markers=[...]")
        else:
            raise InputError(f"{path}: a trajectory needs arrays names, time, positions (has {sorted(keys)})")
    if markers is not None:
        lookup = {n: i for i, n in enumerate(names)}
        alias = {m: m.replace("tongue:", "tongue_n") for m in markers}
        alias.update({m: "marker_" + m for m in markers if m not in lookup and "marker_" + m in lookup})
        missing = [m for m in markers if m not in lookup and alias[m] not in lookup]
        if missing:
            raise InputError(f"{path}: markers {missing} are not in the file")
        cols = [lookup.get(m, lookup.get(alias[m])) for m in markers]
        names, pos = list(markers), np.asarray(pos)[:, cols]
        weights = None if weights is None or len(weights) != len(lookup) else weights[cols]
    return MarkerTrajectory(tuple(names), np.asarray(time, float), np.asarray(pos, float), weights)
