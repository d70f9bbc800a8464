"""Input data of a multi-structure registration: components, target surfaces, landmarks.

Units are metres throughout. A *source component* (SC) is a triangle surface or a volumetric mesh;
a *reference component* (RC) is a source component that has a target surface and/or landmarks
(thesis §3.1.1). Volumetric components register their boundary surface in the correspondence step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from converter.errors import InputError
from converter.registration.elements import NODES_PER_ELEMENT, FloatArray, IntArray, boundary_faces


@dataclass(frozen=True)
class TriangleSurface:
    """A triangle mesh: ``vertices`` (V, 3) in m, ``faces`` (F, 3) 0-based, outward counter-clockwise."""

    vertices: FloatArray
    faces: IntArray

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        f = np.asarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
            raise InputError(f"surface vertices must be a finite (V, 3) array, got shape {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= len(v))):
            raise InputError("surface faces must be a (F, 3) array of vertex indices in range")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)


@dataclass(frozen=True)
class Landmarks:
    """Landmark pairs: node ``indices`` (L,) of a component, ``targets`` (L, 3) in m, and their weight
    relative to one surface correspondence pair (isotropic, unit covariance)."""

    indices: IntArray
    targets: FloatArray
    weight: float = 10.0


@dataclass
class Component:
    """One source component.

    ``nodes`` (N, 3) m; exactly one of ``triangles`` (F, 3) and ``cells`` ({type: (E, n)}) is given.
    ``target`` makes it a reference component; ``shape_weight`` defaults to 1.0 for components with
    target geometry and 3.0 for the others (thesis §3.1.4).
    """

    name: str
    nodes: FloatArray
    triangles: IntArray | None = None
    cells: dict[str, IntArray] | None = None
    target: TriangleSurface | None = None
    landmarks: Landmarks | None = None
    shape_weight: float | None = None
    _surface: IntArray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.nodes = np.asarray(self.nodes, dtype=float)
        if self.nodes.ndim != 2 or self.nodes.shape[1] != 3 or not np.all(np.isfinite(self.nodes)):
            raise InputError(f"component {self.name!r}: nodes must be a finite (N, 3) array")
        if (self.triangles is None) == (self.cells is None):
            raise InputError(f"component {self.name!r}: give either triangles or cells")
        n = len(self.nodes)
        if self.triangles is not None:
            self.triangles = np.asarray(self.triangles, dtype=np.int64)
            _check_conn(self.name, "triangle", self.triangles, 3, n)
        else:
            assert self.cells is not None
            cells = {k: np.asarray(v, dtype=np.int64) for k, v in self.cells.items() if len(v)}
            for kind, conn in cells.items():
                if kind not in NODES_PER_ELEMENT:
                    raise InputError(f"component {self.name!r}: unknown element type {kind!r}")
                _check_conn(self.name, kind, conn, NODES_PER_ELEMENT[kind], n)
            self.cells = cells

    @property
    def is_volumetric(self) -> bool:
        return self.cells is not None

    @property
    def is_reference(self) -> bool:
        return self.target is not None or self.landmarks is not None

    @property
    def weight(self) -> float:
        """Shape-preserving weight w_M of eq. 3.19."""
        if self.shape_weight is not None:
            return float(self.shape_weight)
        return 1.0 if self.target is not None else 3.0

    @property
    def surface_triangles(self) -> IntArray:
        """Boundary triangles (indices into ``nodes``)."""
        if self._surface is None:
            self._surface = self.triangles if self.triangles is not None else boundary_faces(self.cells or {})
        return self._surface


def _check_conn(name: str, kind: str, conn: IntArray, width: int, n: int) -> None:
    if conn.ndim != 2 or conn.shape[1] != width:
        raise InputError(f"component {name!r}: {kind} connectivity must have {width} columns, got {conn.shape}")
    if conn.size and (conn.min() < 0 or conn.max() >= n):
        raise InputError(f"component {name!r}: {kind} connectivity refers to nodes outside 0..{n - 1}")
