"""A person's segmented motion, read and checked as a whole: :func:`load_motion`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from converter.motion.frames import Frame, UnitChoice, load_frames
from converter.motion.manifest import MotionManifest, read_manifest
from converter.motion.tracks import PointTracks, load_tracks


@dataclass(frozen=True)
class MotionSequence:
    """The ``manifest``, every ``frame``'s organ meshes (m, scanner frame), the ``units`` chosen and
    the tissue-point ``tracks`` (m; ``None`` without a ``[tracks]`` table)."""

    manifest: MotionManifest
    frames: list[Frame]
    units: UnitChoice
    tracks: PointTracks | None = None

    def warnings(self) -> list[str]:
        """The repair warnings of every organ in every frame, one line each, naming the frame."""
        return [f"{self.manifest.frame_name(f.index)}: {w}" for f in self.frames for o in f.organs.values() for w in o.warnings]


def load_motion(path: str | Path) -> MotionSequence:
    """Read a ``motion.toml`` (or its folder) and every file it names; everything is checked before
    anything is returned. Raises a one-line :class:`~converter.errors.InputError` naming the file
    and the problem (:mod:`converter.motion.manifest`, :mod:`.frames`, :mod:`.tracks`)."""
    manifest = read_manifest(path)
    frames, units = load_frames(manifest)
    tracks = load_tracks(manifest.tracks, manifest.numbers, units.metres) if manifest.tracks is not None else None
    return MotionSequence(manifest, frames, units, tracks)
