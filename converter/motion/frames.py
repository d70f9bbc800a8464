"""The organ meshes of a motion's frames, in metres, and the motion's length unit.

A frame's surfaces are read with the package's readers
(:func:`converter.subject.manifest.read_mesh_file`: OBJ/STL/PLY/VTK/VTU) and repaired
(:func:`converter.subject.repair.repair_surface`); a label volume is read once per frame
(:mod:`converter.io.labels`) and every declared label meshed by marching cubes in the volume's
affine. Coordinates are then scaled to metres; the frame (axes, origin) stays the scanner's: no
alignment to the template happens here.

Units (:func:`detect_units`): the area-weighted RMS radius of each organ (median over the frames)
is compared with :data:`NOMINAL_RADIUS_M`, an adult's organ sizes to within a factor of 1.5; the
unit (m, cm, mm) that brings the complete organs closest wins, and a unit (declared or detected)
that makes a complete organ more than :data:`SIZE_RATIO` times too large or small is an error
("wrong units"), as is a complete organ whose size in one frame is more than twice or under half its
median over the frames (a frame written in other units).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converter.errors import FormatError, InputError
from converter.io.labels import LabelVolume, label_mesh, read_label_volume
from converter.motion.manifest import MotionManifest
from converter.subject.manifest import UNITS, read_mesh_file
from converter.subject.parts import area_radius
from converter.subject.repair import repair_surface

FloatArray = np.ndarray
IntArray = np.ndarray

NOMINAL_RADIUS_M: dict[str, float] = {
    "cranium": 0.08, "maxilla": 0.035, "jaw": 0.045, "hyoid": 0.018, "tongue": 0.03,
    "soft_palate": 0.012, "face": 0.07, "airway": 0.045,
}
"""Nominal area-weighted RMS radius (m) of each organ's surface (an adult, to within ~1.5x)."""

SIZE_RATIO = 3.0
"""A complete organ may be this many times larger or smaller than nominal (cm and mm differ by 10)."""

FRAME_RATIO = 2.0
"""An organ's size in one frame may differ from its median over the frames by this factor."""


@dataclass(frozen=True)
class RawMesh:
    """A repaired organ surface in file units: ``vertices`` (V, 3), ``faces`` (F, 3), the ``source``
    (file, or ``file#label3``), the metres per unit its file declares (NIfTI header; else None),
    the repair ``notes`` and ``warnings``."""

    vertices: FloatArray
    faces: IntArray
    source: str
    declared_metres: float | None = None
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class OrganMesh:
    """One organ in one frame: ``vertices`` (V, 3) m in the scanner frame, ``faces`` (F, 3), the
    ``source`` file, the repairs (``notes``) and ``warnings``."""

    name: str
    vertices: FloatArray
    faces: IntArray
    source: str
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Frame:
    """Frame ``index`` (0-based) numbered ``number`` at ``time`` (s): its organs (absent optional
    organs are not in ``organs``)."""

    index: int
    number: int
    time: float
    organs: dict[str, OrganMesh]


@dataclass(frozen=True)
class UnitChoice:
    """The motion's ``unit`` (m, cm, mm), ``metres`` per unit, whether it was ``detected``, and the
    size ratios (organ / nominal, median over frames) in that unit."""

    unit: str
    metres: float
    detected: bool
    ratios: dict[str, float]


def _repaired(vertices: FloatArray, faces: IntArray, source: str, name: str, geometry: str, declared: float | None) -> RawMesh:
    fixed = repair_surface(vertices, faces, source, name, complete=geometry == "complete")
    return RawMesh(fixed.vertices, fixed.faces, source, declared, fixed.notes, fixed.warnings)


def _volume_meshes(manifest: MotionManifest, k: int) -> dict[str, RawMesh]:
    volume: LabelVolume = read_label_volume(manifest.volumes[k])
    present = set(volume.labels())
    known = {o.label for o in manifest.organs.values()} | set(manifest.ignore)
    unknown = sorted(present - known)
    if unknown:
        raise InputError(f"{volume.source}: labels {unknown[:12]} are not declared in [volumes] labels of "
                         f"{manifest.path.name} (add them there, or to [volumes] ignore)")
    out = {}
    for organ in manifest.organs.values():
        assert organ.label is not None
        if organ.label not in present:
            if organ.optional:
                continue
            raise InputError(f"{volume.source}: {manifest.frame_name(k)}: label {organ.label} ({organ.name}) is absent "
                             f"(labels present: {sorted(present)[:12]}); declare [organs.{organ.name}] optional = true "
                             "if it is not segmented in every frame")
        v, f = label_mesh(volume, organ.label)
        out[organ.name] = _repaired(v, f, f"{volume.source}#label{organ.label}", organ.name, organ.geometry, volume.metres)
    return out


def read_frame(manifest: MotionManifest, k: int) -> dict[str, RawMesh]:
    """The repaired organ surfaces of frame index ``k`` (0-based), in file units."""
    if manifest.kind == "volumes":
        return _volume_meshes(manifest, k)
    out = {}
    for organ in manifest.organs.values():
        path = organ.files[k]
        if path is None:
            continue
        v, f = read_mesh_file(path)
        out[organ.name] = _repaired(v, f, str(path), organ.name, organ.geometry, None)
    return out


def detect_units(manifest: MotionManifest, frames: list[dict[str, RawMesh]]) -> UnitChoice:
    """The motion's unit (module docstring): declared ``[motion] units`` or NIfTI header units,
    checked; or detected. :class:`InputError` naming the file on a unit that does not fit."""
    declared = {m.declared_metres for f in frames for m in f.values()}
    if None not in declared and len(declared) > 1:
        raise InputError(f"{manifest.path}: the label volumes declare different spatial units ({sorted(declared)} m per unit)")
    header = next(iter(declared)) if len(declared) == 1 and None not in declared else None
    radius: dict[str, list[tuple[float, str]]] = {}
    for f in frames:
        for name, m in f.items():
            radius.setdefault(name, []).append((area_radius(m.vertices, m.faces)[1], m.source))
    median = {n: float(np.median([r for r, _ in rs])) for n, rs in radius.items()}
    for n, rs in radius.items():
        if manifest.organs[n].geometry != "complete":
            continue  # a field of view may cut a partial organ differently in every frame
        for r, source in rs:
            if median[n] > 0 and not 1 / FRAME_RATIO <= r / median[n] <= FRAME_RATIO:
                raise InputError(f"{source}: inconsistent units or size: the {n} is {r / median[n]:.3g}x its median size "
                                 "over the frames (a frame in other units?)")
    complete = [n for n in median if manifest.organs[n].geometry == "complete"] or list(median)

    def badness(metres: float, names: list[str]) -> float:
        return float(sum(abs(np.log(median[n] * metres / NOMINAL_RADIUS_M[n])) for n in names))

    detected = False
    if header is not None:
        if manifest.units != "auto" and not np.isclose(UNITS[manifest.units], header):
            raise InputError(f"{manifest.path}: [motion] units = \"{manifest.units}\" but the label volumes' headers say "
                             f"{header:g} m per unit; remove units or fix the headers")
        metres = header
        unit = next((u for u, m in UNITS.items() if np.isclose(m, metres)), f"{metres:g} m")
    elif manifest.units == "auto":
        unit, detected = min(UNITS, key=lambda u: badness(UNITS[u], complete)), True
        metres = UNITS[unit]
    else:
        unit, metres = manifest.units, UNITS[manifest.units]
    ratios = {n: median[n] * metres / NOMINAL_RADIUS_M[n] for n in median}
    for n, r in ratios.items():
        low = 1 / SIZE_RATIO if manifest.organs[n].geometry == "complete" else 0.05
        if not low <= r <= SIZE_RATIO:
            guess = min(UNITS, key=lambda u: abs(np.log(median[n] * UNITS[u] / NOMINAL_RADIUS_M[n])))
            raise InputError(f"{radius[n][0][1]}: wrong units: in {unit} the {n} is {r:.3g}x an adult's size "
                             f"(it looks like {guess}); fix [motion] units in {manifest.path.name}")
    return UnitChoice(unit, metres, detected, ratios)


def to_metres(k: int, manifest: MotionManifest, raw: dict[str, RawMesh], metres: float) -> Frame:
    """Frame index ``k`` from its raw meshes, scaled to metres."""
    organs = {n: OrganMesh(n, m.vertices * metres, m.faces, m.source, m.notes, m.warnings) for n, m in raw.items()}
    return Frame(k, int(manifest.numbers[k]), float(manifest.times[k]), organs)


def load_frames(manifest: MotionManifest) -> tuple[list[Frame], UnitChoice]:
    """Every frame's meshes (m) and the unit chosen, each frame read and checked before returning.

    Raises :class:`InputError` or :class:`FormatError` (one line, naming the file): unreadable or
    malformed meshes (NaN or infinite vertices, bad indices, empty), label volumes with undeclared
    labels or without a declared label, wrong or inconsistent units.
    """
    raw = []
    for k in range(manifest.n_frames):
        try:
            raw.append(read_frame(manifest, k))
        except FormatError as exc:
            raise InputError(str(exc)) from None
    units = detect_units(manifest, raw)
    return [to_metres(k, manifest, r, units.metres) for k, r in enumerate(raw)], units
