"""``subject.toml``: one person's segmentations, parsed and validated.

Layout (paths relative to the toml file unless given with ``library``)::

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

Every problem raises :class:`~converter.errors.InputError` with a one-line message that names the
file and the problem. Coordinates stay in the file's units here; :mod:`.alignment` converts them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from converter.config import read_toml
from converter.errors import FrankmjError, InputError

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


def _resolve(base: Path, table: dict, key: str, where: str, toml: Path) -> Path:
    value = table.get(key)
    if not isinstance(value, str) or not value:
        raise _err(toml, f"{where}: '{key}' must be a non-empty string")
    p = (base / value).expanduser()
    if not p.is_file():
        raise _err(toml, f"{where}: file {p} not found")
    return p.resolve()


def _library(value: object, where: str, toml: Path) -> Path:
    from converter.data import fetch

    if not isinstance(value, str) or not value:
        raise _err(toml, f"{where}: 'library' must be a non-empty string")
    try:
        return fetch(value)
    except FrankmjError as exc:
        raise _err(toml, f"{where}: library file {value}: {exc}") from None


def check_surface(vertices: FloatArray, faces: IntArray, source: str) -> tuple[FloatArray, IntArray]:
    """Validate a triangle mesh; drop faces with a repeated vertex. Raises on empty, NaN/infinite
    or non-manifold meshes (an edge shared by more than two triangles)."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0:
        raise _err(source, "empty mesh (no vertices or no triangles)")
    if not np.isfinite(v).all():
        bad = int(np.argwhere(~np.isfinite(v))[0][0])
        raise _err(source, f"vertex {bad} (0-based) has a NaN or infinite coordinate")
    if f.min() < 0 or f.max() >= len(v):
        raise _err(source, f"triangle vertex index outside 0..{len(v) - 1}")
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    if len(f) == 0:
        raise _err(source, "empty mesh (every triangle is degenerate)")
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    over = int(np.sum(counts > 2))
    if over:
        raise _err(source, f"non-manifold mesh: {over} edges are shared by more than two triangles")
    used, inv = np.unique(f, return_inverse=True)
    v, f = v[used], inv.reshape(f.shape)  # drop unreferenced vertices
    extent = float(np.ptp(v, axis=0).max())
    if extent <= 0:
        raise _err(source, "degenerate mesh (all vertices coincide)")
    return v, f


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
    coordinates (the affine's units, normally mm). Raises if the label is absent."""
    import nibabel as nib
    from skimage.measure import marching_cubes

    try:
        img = nib.load(str(path))
        data = np.asarray(img.dataobj)
    except Exception as exc:
        raise _err(path, f"cannot read label volume: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    if data.ndim != 3:
        raise _err(path, f"label volume must be 3-D, has shape {data.shape}")
    mask = data == label
    if not mask.any():
        present = [int(x) for x in np.unique(data) if x != 0][:12]
        raise _err(path, f"label {label} is absent from the volume (labels present: {present})")
    padded = np.pad(mask.astype(np.float32), 1)
    verts, faces, _, _ = marching_cubes(padded, level=0.5)
    verts = verts - 1.0
    aff = np.asarray(img.affine, float)
    world = verts @ aff[:3, :3].T + aff[:3, 3]
    if np.linalg.det(aff[:3, :3]) < 0:
        faces = faces[:, ::-1]
    return world, np.asarray(faces, np.int64)


# ---------------------------------------------------------------------------------------------
# parsing


def _organ(name: str, table: object, base: Path, toml: Path) -> OrganInput:
    where = f"[organs.{name}]"
    if name in PLANNED_ORGANS:
        raise _err(toml, f"{where}: organ '{name}' is not modelled by the FRANK template yet")
    if name not in FRANK_ORGANS:
        raise _err(toml, f"{where}: unknown organ '{name}' (known: {', '.join(FRANK_ORGANS)})")
    if not isinstance(table, dict):
        raise _err(toml, f"{where} must be a table")
    unknown = set(table) - {"surface", "library", "labels", "label", "geometry", "overlap_mm"}
    if unknown:
        raise _err(toml, f"{where}: unknown keys {sorted(unknown)}")
    geometry = table.get("geometry", "complete")
    if geometry not in GEOMETRY:
        raise _err(toml, f"{where}: geometry must be 'complete' or 'partial', got {geometry!r}")
    overlap = table.get("overlap_mm")
    if overlap is not None and (isinstance(overlap, bool) or not isinstance(overlap, (int, float)) or not 0 < overlap <= 50):
        raise _err(toml, f"{where}: overlap_mm must be a number of millimetres in (0, 50], got {overlap!r}")
    if overlap is not None and geometry != "partial":
        raise _err(toml, f"{where}: overlap_mm applies to geometry = \"partial\" only")
    given = [k for k in ("surface", "library", "labels") if k in table]
    if len(given) != 1:
        raise _err(toml, f"{where}: give exactly one of 'surface', 'library' or 'labels' (got {given or 'none'})")
    if "labels" in table:
        path = _resolve(base, table, "labels", where, toml)
        label = table.get("label")
        if not isinstance(label, int) or isinstance(label, bool):
            raise _err(toml, f"{where}: 'labels' needs an integer 'label'")
        if not path.name.lower().endswith(LABEL_SUFFIXES):
            raise _err(path, "label volumes must be NIfTI (.nii or .nii.gz)")
        v, f = label_surface(path, label)
        source = f"{path}#label{label}"
    else:
        path = _resolve(base, table, "surface", where, toml) if "surface" in table else _library(table["library"], where, toml)
        v, f = read_mesh_file(path)
        source = str(path)
    v, f = check_surface(v, f, source)
    return OrganInput(name, v, f, geometry, source, None if overlap is None else float(overlap))


def _landmarks(table: object, base: Path, toml: Path) -> list[LandmarkPair]:
    if not isinstance(table, dict):
        raise _err(toml, "[landmarks] must be a table")
    path = _resolve(base, table, "file", "[landmarks]", toml)
    out: list[LandmarkPair] = []
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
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


def _matrix(table: object, base: Path, toml: Path) -> FloatArray:
    if not isinstance(table, dict):
        raise _err(toml, "[alignment] must be a table")
    if isinstance(table.get("matrix"), list):
        m = np.asarray(table["matrix"], dtype=float)
        source: Path | str = toml
    else:
        path = _resolve(base, table, "matrix", "[alignment]", toml)
        try:
            m = np.loadtxt(path, ndmin=2)
        except ValueError as exc:
            raise _err(path, f"cannot parse the 4x4 matrix: {exc}") from None
        source = path
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise _err(source, f"alignment matrix must be a finite 4x4, got shape {m.shape}")
    lin = m[:3, :3]
    s = abs(np.linalg.det(lin)) ** (1 / 3)
    if s <= 0 or np.linalg.det(lin) < 0 or not np.allclose(lin.T @ lin / s**2, np.eye(3), atol=1e-4) or not np.allclose(m[3], [0, 0, 0, 1]):
        raise _err(source, "alignment matrix must be a similarity (rotation x uniform scale + translation, no reflection)")
    return m


def _groups(raw: object, toml: Path) -> tuple[GroupSpec, ...]:
    if not isinstance(raw, list) or not raw:
        raise _err(toml, "[[registration.groups]] must be a non-empty array of tables")
    out = []
    seen: dict[str, str] = {}
    for i, g in enumerate(raw):
        if not isinstance(g, dict):
            raise _err(toml, f"registration group {i} must be a table")
        name = str(g.get("name", f"group{i}"))
        ref = tuple(g.get("reference", ()))
        src = tuple(g.get("source", ()))
        for part in (*ref, *src):
            if part not in FRANK_ORGANS:
                raise _err(toml, f"registration group '{name}': unknown part '{part}'")
        for part in src:
            if part in seen:
                raise _err(toml, f"registration group '{name}': part '{part}' is already deformed by group '{seen[part]}'")
            seen[part] = name
        out.append(GroupSpec(name, ref, src))
    return tuple(out)


def load_subject(path: str | Path) -> SubjectInput:
    """Parse and validate a ``subject.toml`` (organ meshes are read and checked here)."""
    toml = Path(path)
    data = read_toml(toml, "subject")
    base = toml.resolve().parent
    unknown = set(data) - {"subject", "organs", "landmarks", "alignment", "registration"}
    if unknown:
        raise _err(toml, f"unknown sections {sorted(unknown)}")
    subj = data.get("subject", {})
    if not isinstance(subj, dict):
        raise _err(toml, "[subject] must be a table")
    name = str(subj.get("name", base.name))
    units = subj.get("units", "auto")
    if units != "auto" and units not in UNITS:
        raise _err(toml, f"[subject] units must be one of m, cm, mm, auto; got {units!r}")
    template = subj.get("template", "jaw_hyoid_tongue")
    if isinstance(template, list):
        template = tuple(str(t) for t in template)
    elif not isinstance(template, str):
        raise _err(toml, "[subject] template must be a preset name or a list of components")
    organs_raw = data.get("organs")
    if not isinstance(organs_raw, dict) or not organs_raw:
        raise _err(toml, "no [organs.<name>] tables: a subject needs at least one segmented organ")
    organs = {n: _organ(n, t, base, toml) for n, t in organs_raw.items()}
    landmarks = _landmarks(data["landmarks"], base, toml) if "landmarks" in data else []
    alignment = _matrix(data["alignment"], base, toml) if "alignment" in data else None
    reg = data.get("registration", {})
    if not isinstance(reg, dict):
        raise _err(toml, "[registration] must be a table")
    settings = reg.get("settings", "standard")
    if settings not in SETTINGS:
        raise _err(toml, f"[registration] settings must be one of {SETTINGS}, got {settings!r}")
    groups = _groups(reg["groups"], toml) if "groups" in reg else None
    return SubjectInput(name, toml.resolve(), units, template, organs, landmarks, alignment, settings, groups)
