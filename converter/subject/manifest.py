"""``subject.toml``: one person's segmentations, parsed and validated.

Layout (paths relative to the toml file unless given with ``library``)::

    allow_outside = false          # optional, before any table: true lets paths leave the toml's folder
    [subject]
    name = "badin"
    units = "auto"                 # "m", "mm", "cm" or "auto" (detected from the organ extents)
    template = "jaw_hyoid_tongue"  # template preset or list of components (converter.template)

    [organs.jaw]                   # organ names are FRANK part names
    surface = "jaw.obj"            # OBJ, STL, PLY, VTK, VTU (a volume mesh gives its boundary)
    geometry = "complete"          # or "partial" (covers part of the organ, or a different extent)
    overlap_mm = 5.0               # partial only: counterpart distance after alignment (converter.subject.overlap)
    [organs.hyoid]
    library = "tongue3d/geometry/ICPHyoid3.obj"   # a file of the ArtiSynth library (converter.data)
    [organs.tongue]
    labels = "seg.nii.gz"          # label volume (NIfTI) and label id: surface by marching cubes
    label = 3

    [landmarks]                    # optional CSV: part, template x y z (m), subject x y z (subject units)
    file = "landmarks.csv"
    [alignment]                    # optional 4x4 subject -> template frame (subject units in, m out)
    matrix = "init.txt"
    [registration]                 # optional: "fast" or "standard" settings, custom subgroups
    settings = "standard"
    [[registration.groups]]
    name = "bones"
    reference = ["jaw", "hyoid"]
    source = ["cranium", "maxilla", "jaw", "hyoid"]

The file is checked against :data:`SCHEMA` (:mod:`converter.schema`): unknown tables and keys are
errors (with a "did you mean"), every value is type- and range-checked. File paths are resolved
(symlinks included) relative to the toml's folder and must stay inside it, unless the file starts
with ``allow_outside = true`` (before any table). Surfaces are repaired where a registration can use
them (:mod:`.repair`: duplicate vertices merged, degenerate and duplicated triangles removed, tiny
islands dropped, non-manifold edges split); what was repaired is kept as notes and a ``complete``
organ with holes or several components gets a warning (both go into the subject report).

Every problem raises :class:`~converter.errors.InputError` (or, for a malformed mesh file,
:class:`~converter.errors.FormatError`) with a one-line message that names the file and the
problem. Coordinates stay in the file's units here; :mod:`.alignment` converts them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from converter.config import read_checked
from converter.errors import FormatError, FrankmjError, InputError
from converter.schema import Either, FilePath, Flag, Matrix, Names, Number, Table, TableArray, Text
from converter.subject.repair import repair_surface
from converter.template.frank import COMPONENTS, PRESETS

FloatArray = np.ndarray
IntArray = np.ndarray

FRANK_ORGANS: tuple[str, ...] = ("cranium", "maxilla", "jaw", "hyoid", "tongue", "soft_palate", "face", "airway")
"""Organ names a subject may segment: the part (and skin) names of the full FRANK template."""

PLANNED_ORGANS: tuple[str, ...] = ("pharynx", "larynx", "epiglottis", "thyroid", "cricoid", "arytenoid")
"""FRANK organs the template does not model yet (their segmentations cannot be used)."""

UNITS: dict[str, float] = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
"""Metres per subject unit."""

GEOMETRY = ("complete", "partial")
SETTINGS = ("fast", "standard")
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".vtk", ".vtu")
LABEL_SUFFIXES = (".nii", ".nii.gz")

ORGAN_TABLE = Table({
    "surface": FilePath(suffixes=MESH_SUFFIXES),
    "library": Text(),
    "labels": FilePath(suffixes=LABEL_SUFFIXES),
    "label": Number(1, 2**31 - 1, integer=True),  # 0 is the background
    "geometry": Text(choices=GEOMETRY, default="complete"),
    "overlap_mm": Number(0.0, 50.0, open_lo=True, unit="mm"),
}, exclusive=(("surface", "library", "labels"),))
SUBJECT_TABLE = Table({
    "name": Text(max_length=200),
    "units": Text(choices=("auto", *UNITS), default="auto"),
    "template": Either((Text(choices=tuple(PRESETS)), Names(choices=COMPONENTS, min_items=1)), default="jaw_hyoid_tongue"),
})
REGISTRATION_TABLE = Table({
    "settings": Text(choices=SETTINGS, default="standard"),
    "groups": TableArray(Table({"name": Text(max_length=200), "reference": Names(choices=FRANK_ORGANS, default=[]),
                                "source": Names(choices=FRANK_ORGANS, default=[])})),
})
SCHEMA = Table({
    "allow_outside": Flag(default=False),
    "subject": SUBJECT_TABLE,
    "organs": Table(values=ORGAN_TABLE, key_choices=FRANK_ORGANS, key_noun="organ",
                    refused={p: f"organ '{p}' is not modelled by the FRANK template yet" for p in PLANNED_ORGANS}),
    "landmarks": Table({"file": FilePath()}, required=("file",)),
    "alignment": Table({"matrix": Either((Matrix(4, 4), FilePath()))}, required=("matrix",)),
    "registration": REGISTRATION_TABLE,
}, outside_key="allow_outside")
"""What a ``subject.toml`` may hold (:mod:`converter.schema`)."""


@dataclass(frozen=True)
class OrganInput:
    """One segmented organ: triangle ``vertices`` (V, 3) in the subject's file units and frame,
    ``faces`` (F, 3), ``geometry`` "complete" or "partial", and the ``source`` file it came from."""

    name: str
    vertices: FloatArray
    faces: IntArray
    geometry: str
    source: str
    overlap_mm: float | None = None
    repairs: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class LandmarkPair:
    """A template point on ``part`` (template frame, m) and the subject point it must reach
    (subject frame and units)."""

    part: str
    template: FloatArray
    subject: FloatArray


@dataclass(frozen=True)
class GroupSpec:
    """A registration subgroup (thesis Table 3.4): ``reference`` components give correspondences,
    ``source`` components are deformed (a part belongs to the source list of one group only)."""

    name: str
    reference: tuple[str, ...]
    source: tuple[str, ...]


@dataclass
class SubjectInput:
    """A parsed, validated ``subject.toml``."""

    name: str
    path: Path
    units: str
    template: str | tuple[str, ...]
    organs: dict[str, OrganInput]
    landmarks: list[LandmarkPair] = field(default_factory=list)
    alignment: FloatArray | None = None
    settings: str = "standard"
    groups: tuple[GroupSpec, ...] | None = None


# ---------------------------------------------------------------------------------------------
# helpers


def _err(path: Path | str, message: str) -> InputError:
    return InputError(f"{path}: {message}")


def _library(value: object, where: str, toml: Path) -> Path:
    from converter.data import fetch

    if not isinstance(value, str) or not value:
        raise _err(toml, f"{where}: 'library' must be a non-empty string")
    try:
        return fetch(value)
    except FrankmjError as exc:
        raise _err(toml, f"{where}: library file {value}: {exc}") from None


def read_mesh_file(path: Path) -> tuple[FloatArray, IntArray]:
    """Triangles of an OBJ/STL/PLY surface, or of a VTK/VTU mesh (its triangles, or the boundary of
    its volume cells); coordinates in file units."""
    name = path.name.lower()
    if name.endswith((".obj", ".stl", ".ply")):
        from converter.io.surface import read_surface

        try:
            m = read_surface(path)
        except FrankmjError as exc:
            raise InputError(str(exc)) from None
        return m.vertices, m.faces
    if name.endswith((".vtk", ".vtu")):
        return _read_meshio(path)
    raise _err(path, f"unsupported mesh format (expected one of {', '.join(MESH_SUFFIXES)})")


def _read_meshio(path: Path) -> tuple[FloatArray, IntArray]:
    import meshio

    from converter.registration.elements import boundary_faces

    try:
        m = meshio.read(str(path))
    except Exception as exc:  # meshio raises many types for malformed files
        raise _err(path, f"cannot read mesh: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    if tris:
        return np.asarray(m.points, float)[:, :3], np.concatenate(tris).astype(np.int64)
    vol = {"tetra": "tet", "hexahedron": "hex", "wedge": "wedge"}
    cells = {vol[c.type]: np.asarray(c.data, np.int64) for c in m.cells if c.type in vol}
    if not cells:
        raise _err(path, "no triangles or volume cells (tetra, hexahedron, wedge)")
    if "wedge" in cells:  # VTK wedge (0 1 2 bottom, 3 4 5 top) matches the frankmj order
        pass
    return np.asarray(m.points, float)[:, :3], boundary_faces(cells)


def label_surface(path: Path, label: int) -> tuple[FloatArray, IntArray]:
    """Marching-cubes surface of ``label`` in a NIfTI label volume, in the volume's world
    coordinates (the affine's units, normally mm); :mod:`converter.io.labels`. Raises if the label is absent."""
    from converter.io.labels import label_mesh, read_label_volume

    try:
        return label_mesh(read_label_volume(path), label)
    except FormatError as exc:
        raise InputError(str(exc)) from None


# ---------------------------------------------------------------------------------------------
# parsing


def _organ(name: str, table: dict, toml: Path) -> OrganInput:
    where = f"[organs.{name}]"
    geometry = table["geometry"]
    if "overlap_mm" in table and geometry != "partial":
        raise _err(toml, f"{where}: overlap_mm applies to geometry = \"partial\" only")
    if "labels" in table:
        if "label" not in table:
            raise _err(toml, f"{where}: 'labels' needs an integer 'label'")
        path = table["labels"]
        v, f = label_surface(path, table["label"])
        source = f"{path}#label{table['label']}"
    else:
        if "label" in table:
            raise _err(toml, f"{where}: 'label' applies to 'labels' only")
        path = table["surface"] if "surface" in table else _library(table["library"], where, toml)
        v, f = read_mesh_file(path)
        source = str(path)
    fixed = repair_surface(v, f, source, name, complete=geometry == "complete")
    return OrganInput(name, fixed.vertices, fixed.faces, geometry, source, table.get("overlap_mm"), fixed.notes, fixed.warnings)


def _landmarks(path: Path) -> list[LandmarkPair]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _err(path, f"cannot read the landmarks file ({exc})") from None
    out: list[LandmarkPair] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        cols = [c.strip() for c in s.replace(";", ",").split(",")] if "," in s or ";" in s else s.split()
        if len(cols) != 7:
            raise _err(f"{path}:{lineno}", f"expected 7 columns (part, tx, ty, tz, sx, sy, sz), got {len(cols)}")
        try:
            nums = np.array([float(c) for c in cols[1:]])
        except ValueError:
            if not out and lineno == 1:
                continue  # header line
            raise _err(f"{path}:{lineno}", "non-numeric coordinate") from None
        if not np.isfinite(nums).all():
            raise _err(f"{path}:{lineno}", "NaN or infinite coordinate")
        if cols[0] not in FRANK_ORGANS:
            raise _err(f"{path}:{lineno}", f"unknown part '{cols[0]}'")
        out.append(LandmarkPair(cols[0], nums[:3], nums[3:]))
    return out


def _matrix(value: list | Path, toml: Path) -> FloatArray:
    if isinstance(value, list):
        m = np.asarray(value, dtype=float)
        source: Path | str = toml
    else:
        try:
            m = np.loadtxt(value, ndmin=2)
        except (ValueError, UnicodeDecodeError) as exc:
            raise _err(value, f"cannot parse the 4x4 matrix: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        source = value
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise _err(source, f"alignment matrix must be a finite 4x4, got shape {m.shape}")
    lin = m[:3, :3]
    s = abs(np.linalg.det(lin)) ** (1 / 3)
    if s <= 0 or np.linalg.det(lin) < 0 or not np.allclose(lin.T @ lin / s**2, np.eye(3), atol=1e-4) or not np.allclose(m[3], [0, 0, 0, 1]):
        raise _err(source, "alignment matrix must be a similarity (rotation x uniform scale + translation, no reflection)")
    return m


def _groups(raw: list[dict], toml: Path) -> tuple[GroupSpec, ...]:
    out = []
    seen: dict[str, str] = {}
    for i, g in enumerate(raw):
        name = g.get("name", f"group{i}")
        for part in g["source"]:
            if part in seen:
                raise _err(toml, f"registration group '{name}': part '{part}' is already deformed by group '{seen[part]}'")
            seen[part] = name
        out.append(GroupSpec(name, tuple(g["reference"]), tuple(g["source"])))
    return tuple(out)


def load_subject(path: str | Path) -> SubjectInput:
    """Parse and validate a ``subject.toml`` (:data:`SCHEMA`; organ meshes are read and repaired here)."""
    toml = Path(path)
    data = read_checked(toml, "subject", SCHEMA)
    subj = data.get("subject", SUBJECT_TABLE.defaults())
    template = subj["template"]
    organs_raw = data.get("organs")
    if not organs_raw:
        raise _err(toml, "no [organs.<name>] tables: a subject needs at least one segmented organ")
    organs = {n: _organ(n, t, toml) for n, t in organs_raw.items()}
    landmarks = _landmarks(data["landmarks"]["file"]) if "landmarks" in data else []
    alignment = _matrix(data["alignment"]["matrix"], toml) if "alignment" in data else None
    reg = data.get("registration", REGISTRATION_TABLE.defaults())
    groups = _groups(reg["groups"], toml) if "groups" in reg else None
    return SubjectInput(subj.get("name", toml.resolve().parent.name), toml.resolve(), subj["units"],
                        tuple(template) if isinstance(template, list) else template, organs, landmarks, alignment,
                        reg["settings"], groups)
