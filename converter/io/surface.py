"""Reader for triangle surface meshes (OBJ, STL, PLY).

Vertex order is preserved so that vertex indices stay meaningful (the airway skin, the soft-palate
postures and the marker projections all refer to OBJ vertex numbers):

* **OBJ** is parsed here directly: ``v`` lines in file order, ``f`` lines with ``i``, ``i/t``,
  ``i//n`` or ``i/t/n`` references (1-based, negative = relative), polygons fan-triangulated as
  ``(0, k, k+1)``. Texture coordinates, normals, groups and materials are ignored. (trimesh is not
  used for OBJ because it duplicates vertices that carry several texture coordinates, e.g.
  ``badinairwaylips_morphed_n.obj`` has 8064 vertices but loads as 9608 in trimesh.)
* **STL / PLY** go through ``trimesh.load(..., process=False, maintain_order=True)``: no merging,
  no reordering (an STL therefore has 3 unshared vertices per triangle).

Coordinates are in the **file's units** (the jawTongue OBJs are in m, ``softpalate_*.obj`` and the
dynjaw meshes in mm); nothing is scaled. Faces keep their winding.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from converter.errors import FormatError
from converter.io._text import read_lines, split_numbers

__all__ = ["SurfaceMesh", "read_surface", "validate_triangles"]


@dataclass
class SurfaceMesh:
    """A triangle mesh: ``vertices`` (V, 3) float64 in file units, ``faces`` (F, 3) int64 0-based."""

    vertices: np.ndarray
    faces: np.ndarray
    source: str = ""

    def volume(self) -> float:
        """Signed enclosed volume (file units cubed) by the divergence theorem; meaningful only for
        a closed, consistently outward-wound mesh."""
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    verts: list[list[float]] = []
    faces: list[tuple[int, int, int]] = []
    for lineno, text in enumerate(read_lines(path), start=1):
        s = text.strip()
        if not s or s[0] == "#":
            continue
        tag, _, rest = s.partition(" ")
        if tag == "v":
            vals = split_numbers(rest, path, lineno, what="vertex coordinate")
            if len(vals) not in (3, 4, 6, 7):  # x y z [w] or x y z r g b
                raise FormatError(path, f"vertex needs 3 coordinates, got {len(vals)} numbers", line=lineno)
            verts.append(vals[:3])
        elif tag == "f":
            refs = rest.split()
            if len(refs) < 3:
                raise FormatError(path, f"face needs at least 3 vertices, got {len(refs)}", line=lineno)
            idx = []
            for r in refs:
                head = r.split("/", 1)[0]
                try:
                    k = int(head)
                except ValueError:
                    raise FormatError(path, f"bad face vertex reference {r!r}", line=lineno) from None
                if k == 0:
                    raise FormatError(path, "face vertex index 0 (OBJ indices are 1-based)", line=lineno)
                k = k - 1 if k > 0 else len(verts) + k
                if not 0 <= k < len(verts):
                    raise FormatError(path, f"face references vertex {head}, but only {len(verts)} vertices "
                                      "are defined so far", line=lineno)
                idx.append(k)
            for j in range(1, len(idx) - 1):
                faces.append((idx[0], idx[j], idx[j + 1]))
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def _read_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        mesh = trimesh.load(str(path), process=False, maintain_order=True, force="mesh")
    except Exception as exc:  # trimesh raises many types for malformed files
        raise FormatError(path, f"cannot parse mesh: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh):
        raise FormatError(path, "file does not contain a triangle mesh")
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def read_surface(path: str | Path) -> SurfaceMesh:
    """Read an OBJ, STL or PLY triangle mesh (file units, vertex order and winding as stored).

    Raises:
        FormatError: unsupported extension, unparsable file, or what :func:`validate_triangles`
            refuses (no vertices or no faces, NaN/infinite vertices, face indices out of range).
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext == ".obj":
        v, f = _read_obj(p)
    elif ext in (".stl", ".ply"):
        v, f = _read_trimesh(p)
    else:
        raise FormatError(p, f"unsupported surface format {ext!r} (expected .obj, .stl or .ply)")
    v, f = validate_triangles(v, f, p)
    return SurfaceMesh(vertices=v, faces=f, source=str(p))


def validate_triangles(vertices: np.ndarray, faces: np.ndarray, source: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``vertices`` (V, 3) float64 and ``faces`` (F, 3) int64 of a triangle mesh read from ``source``,
    checked: :class:`FormatError` naming ``source`` if it has no vertices or no faces, a NaN or
    infinite coordinate, or a face index outside 0..V-1 (every reader of triangles shares this)."""
    try:
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FormatError(source, f"not a triangle mesh ({exc})") from None
    if len(v) == 0:
        raise FormatError(source, "mesh has no vertices")
    if len(f) == 0:
        raise FormatError(source, "mesh has no faces")
    if not np.isfinite(v).all():
        bad = int(np.argwhere(~np.isfinite(v))[0][0])
        raise FormatError(source, f"vertex {bad} (0-based) has a NaN or infinite coordinate")
    if f.min() < 0 or f.max() >= len(v):
        raise FormatError(source, f"face index out of range 0..{len(v) - 1}")
    return v, f
