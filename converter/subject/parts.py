"""The template's parts as registration geometry: world node positions at rest (m) plus triangles
(rigid parts, skins) or cells (soft parts).

Organs a subject segments but the chosen template preset lacks can still guide the registration as
*auxiliary* components when frankmj knows their template geometry (the airway skin mesh, which is
registered and reported but not exported when the template has no airway).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converter.errors import InputError
from converter.registration.elements import boundary_faces
from converter.template.model import Template

FloatArray = np.ndarray
IntArray = np.ndarray

AUXILIARY_FILES: dict[str, str] = {"airway": "jawTongue/geometry/badinairwaylips_morphed_n.obj"}
"""Library meshes (m, Badin frame) of organs that may join the registration without being exported."""


@dataclass
class PartGeometry:
    """One template part for registration: ``nodes`` (N, 3) m at rest in the template frame, and
    either ``triangles`` (F, 3) or ``cells`` (type -> (E, n)). ``kind`` is "rigid", "soft", "skin"
    or "auxiliary"."""

    name: str
    kind: str
    nodes: FloatArray
    triangles: IntArray | None = None
    cells: dict[str, IntArray] | None = None

    @property
    def surface(self) -> IntArray:
        """Boundary triangles (indices into ``nodes``)."""
        if self.triangles is not None:
            return self.triangles
        assert self.cells is not None
        return boundary_faces(self.cells)


def world_vertices(pose: FloatArray, local: FloatArray) -> FloatArray:
    """Body-local points (N, 3) to world with a 4x4 ``pose``."""
    pose = np.asarray(pose, float)
    return np.asarray(local, float) @ pose[:3, :3].T + pose[:3, 3]


def local_vertices(pose: FloatArray, world: FloatArray) -> FloatArray:
    """World points (N, 3) to body-local with a 4x4 ``pose`` (rigid)."""
    pose = np.asarray(pose, float)
    return (np.asarray(world, float) - pose[:3, 3]) @ pose[:3, :3]


def template_parts(template: Template, extra: tuple[str, ...] = ()) -> dict[str, PartGeometry]:
    """Every rigid, soft and skin part of ``template`` plus the auxiliary organs named in ``extra``
    that the template lacks. Raises :class:`InputError` for an organ frankmj cannot provide."""
    out: dict[str, PartGeometry] = {}
    for name, part in template.rigid.items():
        out[name] = PartGeometry(name, "rigid", world_vertices(part.pose, part.mesh.vertices), triangles=np.asarray(part.mesh.faces, np.int64))
    for name, soft in template.soft.items():
        out[name] = PartGeometry(name, "soft", np.asarray(soft.nodes, float), cells={k: np.asarray(v, np.int64) for k, v in soft.cells.items() if len(v)})
    for name, skin in template.skins.items():
        out[name] = PartGeometry(name, "skin", np.asarray(skin.mesh.vertices, float), triangles=np.asarray(skin.mesh.faces, np.int64))
    for name in extra:
        if name in out:
            continue
        if name not in AUXILIARY_FILES:
            raise InputError(f"organ '{name}' is not part of template '{template.name}'; choose a template that has it "
                             "(e.g. [subject] template = \"frank\")")
        from converter.data import fetch
        from converter.io.surface import read_surface

        m = read_surface(fetch(AUXILIARY_FILES[name]))
        out[name] = PartGeometry(name, "auxiliary", m.vertices, triangles=m.faces)
    return out


def surface_samples(vertices: FloatArray, faces: IntArray, count: int, seed: int = 0) -> tuple[FloatArray, IntArray, FloatArray]:
    """``count`` area-weighted random points on a triangle mesh: points (count, 3), their faces and
    barycentric coordinates (deterministic for a given ``seed``)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    rng = np.random.default_rng(seed)
    p = area / area.sum() if area.sum() > 0 else None
    idx = rng.choice(len(f), size=count, p=p)
    r = rng.random((count, 2))
    flip = r.sum(axis=1) > 1
    r[flip] = 1 - r[flip]
    bary = np.column_stack([1 - r.sum(axis=1), r[:, 0], r[:, 1]])
    pts = np.einsum("qk,qki->qi", bary, v[f[idx]])
    return pts, idx, bary


def area_radius(vertices: FloatArray, faces: IntArray) -> tuple[FloatArray, float]:
    """Area-weighted centroid (3,) and RMS radius (same units) of a triangle surface."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cen = tri.mean(axis=1)
    w = area / max(area.sum(), 1e-300)
    c = w @ cen
    r2 = w @ np.sum((cen - c) ** 2, axis=1)
    return c, float(np.sqrt(r2))


def submesh(faces: IntArray) -> tuple[IntArray, IntArray]:
    """The vertex indices ``faces`` use (sorted) and the faces renumbered into them."""
    f = np.asarray(faces, np.int64)
    used, inv = np.unique(f, return_inverse=True)
    return used, inv.reshape(f.shape)


def compact(vertices: FloatArray, faces: IntArray) -> tuple[FloatArray, IntArray]:
    """The mesh without unreferenced vertices (faces renumbered)."""
    used, f = submesh(faces)
    return np.asarray(vertices, float)[used], f
