"""Airway mucosa skin of the FRANK template (distance-weighted skinning to its master parts).

The airway (``jawTongue/geometry/badinairwaylips_morphed_n.obj``: metres, Badin frame, 8064
vertices, 15315 triangles, open) is not simulated: each vertex follows its *master* parts by
distance-weighted skinning (Tang 2017, eq. 2.7; ArtiSynth ``SkinMeshBody`` as used by
``jawTongue/AirwaySkinDemo``; notes §6):

* for every vertex v and master i the distance d_i from v to the master's surface at rest is
  computed (rigid masters: the part mesh posed by ``RigidPart.pose``; soft masters: the boundary
  surface of the FEM, 0 for a vertex inside the FEM);
* the weights are inverse-square relative to the nearest master, w_i = (d_min / d_i)^2 (so the
  nearest master gets 1), then normalised to sum to 1;
* for a soft master the vertex is bound to the nearest point of the FEM (the containing element's
  shape functions if the vertex is inside, else the nearest boundary point's element), stored as an
  :class:`~converter.template.model.EmbeddedPoint` (displacement form: v = v0 + sum_i N_i (x_i - x_i0)).

The geometric helpers (shape functions, locating points in an FEM, nearest boundary points) live in
:mod:`converter.template.embed`; exact point-to-triangle-mesh distances in
:func:`converter.geometry.closest_points_on_mesh`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from converter.data import fetch
from converter.errors import DataError
from converter.geometry import closest_points_on_mesh
from converter.io.surface import read_surface
from converter.template.embed import embedded_points, locate_points
from converter.template.model import (
    EmbeddedPoint,
    Provenance,
    SkinSurface,
    SoftPart,
    SurfaceMesh,
    Template,
)

AIRWAY_OBJ = "jawTongue/geometry/badinairwaylips_morphed_n.obj"
DEFAULT_MASTERS: tuple[str, ...] = ("jaw", "maxilla", "tongue", "soft_palate", "face")
"""Masters of the airway skin, in order (thesis §2.2.1; notes §6), when present in the template."""

MIN_DISTANCE = 1e-6
"""Distances below this (m) are clamped to it in the weight formula (vertex on / inside a master)."""


# ---------------------------------------------------------------------------------------------
# Skinning


def _rigid_world_mesh(template: Template, name: str) -> SurfaceMesh:
    part = template.rigid[name]
    pose = np.asarray(part.pose, float)
    v = part.mesh.vertices @ pose[:3, :3].T + pose[:3, 3]
    return SurfaceMesh(vertices=v, faces=part.mesh.faces)


def skin_weights(distances: NDArray[np.float64]) -> NDArray[np.float64]:
    """Thesis eq. 2.7 weights from master distances ``(V, M)`` (m): w = (d_min/d)^2, normalised.

    Distances are clamped below at :data:`MIN_DISTANCE`, so a vertex on or inside a master is bound
    (almost) entirely to it.
    """
    d = np.maximum(np.asarray(distances, float), MIN_DISTANCE)
    w = (d.min(axis=1, keepdims=True) / d) ** 2
    return w / w.sum(axis=1, keepdims=True)


def soft_master_binding(part: SoftPart, points: NDArray[np.float64]) -> tuple[NDArray[np.float64], list[EmbeddedPoint]]:
    """Distances (0 inside) from ``points`` to a soft part and their nearest-point embeddings."""
    loc = locate_points(part.nodes, part.cells, points)
    return loc.distance, embedded_points(part.name, part.cells, loc)


def build_airway(
    template: Template,
    masters: tuple[str, ...] = DEFAULT_MASTERS,
    mesh: SurfaceMesh | None = None,
    name: str = "airway",
) -> SkinSurface:
    """Skin the Badin airway surface to the parts of ``template`` named in ``masters``.

    Args:
        template: parts at rest (rigid meshes posed by ``RigidPart.pose``; soft nodes in world).
        masters: candidate master names, in order; those absent from the template are skipped.
        mesh: the surface to skin (m, world at rest); default the Badin airway OBJ.
        name: name of the returned skin.

    Returns:
        A :class:`SkinSurface` whose ``weights`` (V, M) follow thesis eq. 2.7 and whose
        ``embeddings`` bind every vertex to each soft master's nearest point.

    Raises:
        DataError: no master of ``masters`` is present in the template.
    """
    sources: tuple[str, ...] = ()
    if mesh is None:
        mesh = read_surface(fetch(AIRWAY_OBJ))
        sources = (AIRWAY_OBJ,)
    present = [m for m in masters if m in template.rigid or m in template.soft]
    if not present:
        raise DataError(f"template {template.name!r} has none of the airway masters {masters}")
    v = np.asarray(mesh.vertices, float)
    dist = np.zeros((len(v), len(present)))
    embeddings: dict[str, list[EmbeddedPoint]] = {}
    for j, m in enumerate(present):
        if m in template.rigid:
            wm = _rigid_world_mesh(template, m)
            _, dist[:, j], _ = closest_points_on_mesh(v, wm.vertices, wm.faces)
        else:
            dist[:, j], embeddings[m] = soft_master_binding(template.soft[m], v)
    prov = Provenance(
        sources=sources,
        source_units="m",
        notes="skinning weights: thesis eq. 2.7, w_i = (d_min/d_i)^2 normalised; masters "
        + ", ".join(present),
    )
    return SkinSurface(name=name, mesh=mesh, masters=present, weights=skin_weights(dist), embeddings=embeddings, provenance=prov)
