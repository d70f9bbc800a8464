"""Registration tools a user would reach for, run on the same inputs (surface only; interior
nodes follow by the interpolation MMRep uses):

* :func:`nricp` - ``trimesh.registration.nricp_amberg`` (optimal-step non-rigid ICP, Amberg 2007);
* :func:`cpd` - pycpd's deformable Coherent Point Drift (Myronenko & Song 2010), when installed.
"""

from __future__ import annotations

import numpy as np
import trimesh

from converter.errors import InputError
from converter.registration.baselines.interpolation import interpolate_displacement
from converter.registration.elements import FloatArray, IntArray
from converter.registration.meshes import TriangleSurface


def _extend(nodes: FloatArray, faces: IntArray, surface_positions: FloatArray) -> FloatArray:
    used = np.unique(faces)
    x = nodes + interpolate_displacement(nodes[used], surface_positions[used] - nodes[used], nodes)
    x[used] = surface_positions[used]
    return x


def nricp(nodes: FloatArray, faces: IntArray, target: TriangleSurface) -> FloatArray:
    """Non-rigid ICP of the surface (``faces`` over ``nodes``, m) to ``target``; all nodes returned."""
    used = np.unique(faces)
    remap = np.full(len(nodes), -1)
    remap[used] = np.arange(len(used))
    src = trimesh.Trimesh(nodes[used], remap[faces], process=False)
    tgt = trimesh.Trimesh(target.vertices, target.faces, process=False)
    out = np.asarray(trimesh.registration.nricp_amberg(src, tgt))
    surf = nodes.copy()
    surf[used] = out
    return _extend(nodes, faces, surf)


def cpd_available() -> bool:
    try:
        import pycpd  # noqa: F401
    except ImportError:
        return False
    return True


def cpd(nodes: FloatArray, faces: IntArray, target: TriangleSurface, samples: int = 3000, seed: int = 0, alpha: float = 2.0, beta: float = 2.0) -> FloatArray:
    """Deformable CPD of the surface nodes to a seeded sample of target vertices; all nodes returned.

    Coordinates are normalised by the target's RMS radius (``beta`` in those units).
    """
    try:
        from pycpd import DeformableRegistration
    except ImportError as exc:
        raise InputError("pycpd is not installed (pip install pycpd)") from exc
    used = np.unique(faces)
    tv = target.vertices
    if len(tv) > samples:
        tv = tv[np.sort(np.random.default_rng(seed).choice(len(tv), samples, replace=False))]
    c = tv.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((tv - c) ** 2, axis=1))))
    reg = DeformableRegistration(X=(tv - c) / s, Y=(nodes[used] - c) / s, alpha=alpha, beta=beta, max_iterations=150, tolerance=1e-6)
    ty, _ = reg.register()
    surf = nodes.copy()
    surf[used] = np.asarray(ty) * s + c
    return _extend(nodes, faces, surf)
