"""Marker target trajectories: files, recorded forward runs, marker selection, synthetic motions.

A target trajectory holds, for ``nm`` markers (model **site** names), positions over time in the
world frame (m)::

    time       (T,)        s, increasing, time[0] = start of the run (normally 0)
    positions  (T, nm, 3)  m
    names      (nm,)       site names of the model (``tongue_n869``, ``marker_lowerincisor``, ...)
    parts      (nm,)       optional label per marker ("tongue", "jaw", ...) for per-part errors
    weights    (nm,)       optional per-marker weight of the tracking term (default 1)

saved as ``.npz`` with exactly these keys (:meth:`TargetTrajectory.save` / :func:`load_targets`).
Between samples the position is interpolated linearly; before the first and after the last sample
it is held.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from converter.errors import InputError


def interpolate_held(time: np.ndarray, positions: np.ndarray, t: float) -> np.ndarray:
    """Positions at time ``t`` from samples ``positions[k]`` at increasing ``time[k]`` (s):
    linear between samples, held at the first/last sample outside them. Returns a new array."""
    if len(time) == 1 or t <= time[0]:
        return positions[0].copy()
    if t >= time[-1]:
        return positions[-1].copy()
    k = int(np.searchsorted(time, t, side="right")) - 1
    s = (t - time[k]) / (time[k + 1] - time[k])
    return (1.0 - s) * positions[k] + s * positions[k + 1]


@dataclass
class TargetTrajectory:
    """Target positions of named model sites over time (SI; see the module docstring)."""

    time: np.ndarray
    positions: np.ndarray
    names: list[str]
    parts: list[str]
    weights: np.ndarray

    def __post_init__(self) -> None:
        self.time = np.asarray(self.time, float)
        self.positions = np.asarray(self.positions, float)
        self.weights = np.asarray(self.weights, float)
        T, nm = len(self.time), len(self.names)
        if self.positions.shape != (T, nm, 3):
            raise InputError(f"target positions have shape {self.positions.shape}, expected ({T}, {nm}, 3)")
        if T < 1 or (T > 1 and not np.all(np.diff(self.time) > 0)):
            raise InputError("target times must be increasing")
        if len(self.parts) != nm or self.weights.shape != (nm,):
            raise InputError("target parts/weights must have one entry per marker")
        if not np.isfinite(self.positions).all() or np.any(self.weights < 0):
            raise InputError("target positions must be finite and weights non-negative")

    @property
    def n(self) -> int:
        return len(self.names)

    def at(self, t: float) -> np.ndarray:
        """(nm, 3) target positions (m) at time t (linear interpolation, held outside the samples)."""
        return interpolate_held(self.time, self.positions, t)

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, time=self.time, positions=self.positions, names=np.array(self.names),
                            parts=np.array(self.parts), weights=self.weights)

    def select(self, names: list[str]) -> TargetTrajectory:
        """The sub-trajectory of the given markers, in that order."""
        pos = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in pos]
        if missing:
            raise InputError(f"markers not in the target trajectory: {missing}")
        ix = [pos[n] for n in names]
        return TargetTrajectory(self.time, self.positions[:, ix], list(names), [self.parts[i] for i in ix],
                                self.weights[ix])


def load_targets(path: str | Path) -> TargetTrajectory:
    """Read a target trajectory ``.npz`` (keys: time, positions, names; optional parts, weights)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: target trajectory file not found")
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable .npz file ({exc})") from None
    for key in ("time", "positions", "names"):
        if key not in z:
            raise InputError(f"{path}: missing array '{key}' (need time, positions, names)")
    names = [str(n) for n in z["names"]]
    parts = [str(p) for p in z["parts"]] if "parts" in z else [guess_part(n) for n in names]
    weights = z["weights"] if "weights" in z else np.ones(len(names))
    try:
        return TargetTrajectory(z["time"], z["positions"], names, parts, weights)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def guess_part(site: str) -> str:
    """Part label from a site name: ``tongue_n12`` -> tongue; ``marker_*``/``jaw_*`` -> jaw; else the prefix."""
    if site.startswith("marker_"):
        return "jaw"
    return site.split("_", 1)[0]


def site_body_part(model: mujoco.MjModel, site_id: int) -> str:
    """Name of the rigid body (or flex part) that carries a site: 'jaw', 'hyoid', 'tongue', 'world'."""
    body = int(model.site_bodyid[site_id])
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or "world"
    return name.split("_v", 1)[0] if "_v" in name else name


# ---------------------------------------------------------------------------------------------
# Marker selection


def flex_surface(model: mujoco.MjModel, flex_id: int, xpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(boundary vertex indices, outward unit vertex normals (nvert, 3)) of a 3D flex at positions xpos.

    Indices are local to the flex (0 .. flex_vertnum-1); ``xpos`` are its vertex positions (nvert, 3).
    Normals are the area-weighted sums of the outward normals of the boundary triangles.
    """
    dim = int(model.flex_dim[flex_id])
    if dim != 3:
        raise InputError("dorsum marker selection needs a 3D (tet) flex")
    num = int(model.flex_elemnum[flex_id])
    adr = int(model.flex_elemdataadr[flex_id])
    tets = model.flex_elem[adr: adr + 4 * num].reshape(num, 4)
    faces: Counter = Counter()
    local = ((0, 1, 2, 3), (0, 1, 3, 2), (0, 2, 3, 1), (1, 2, 3, 0))
    for t in tets:
        for a, b, c, _ in local:
            faces[tuple(sorted((t[a], t[b], t[c])))] += 1
    normals = np.zeros((len(xpos), 3))
    for t in tets:
        for a, b, c, o in local:
            tri = (t[a], t[b], t[c])
            if faces[tuple(sorted(tri))] != 1:
                continue
            p0, p1, p2 = xpos[list(tri)]
            n = np.cross(p1 - p0, p2 - p0)
            if np.dot(n, xpos[t[o]] - p0) > 0:
                n = -n
            normals[list(tri)] += n
    boundary = np.flatnonzero(np.linalg.norm(normals, axis=1) > 0)
    normals[boundary] /= np.linalg.norm(normals[boundary], axis=1, keepdims=True)
    return boundary, normals


def dorsum_sites(model: mujoco.MjModel, index: dict, count: int = 35, flex: str = "tongue",
                 up: float = 0.0, back: float = 0.5) -> list[str]:
    """Site names of ``count`` tongue-dorsum nodes nearest the mid-sagittal plane (rest posture).

    Rule (reproducible, depends only on the model): the free surface nodes of the flex (those with a
    ``<flex>_n<i>`` site) whose outward vertex normal points up (n_z > ``up``) or back (n_x >
    ``back``; +x is posterior in the Badin frame), ordered by |y| (distance from the mid-sagittal
    plane, rounded to 0.1 mm), then x, then y; the first ``count``.
    """
    info = index.get("flexes", {}).get(flex)
    if info is None:
        raise InputError(f"the model has no flex '{flex}' for dorsum markers")
    fid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, flex)
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    mujoco.mj_flex(model, d)
    adr, num = int(model.flex_vertadr[fid]), int(model.flex_vertnum[fid])
    xpos = d.flexvert_xpos[adr: adr + num]
    boundary, normals = flex_surface(model, fid, xpos)
    nodes = info["vertex_nodes"]
    sites = info["node_sites"]
    cand = [v for v in boundary if str(nodes[v]) in sites and (normals[v, 2] > up or normals[v, 0] > back)]
    if len(cand) < count:
        raise InputError(f"only {len(cand)} dorsum surface nodes on '{flex}', asked for {count}")
    cand.sort(key=lambda v: (round(abs(float(xpos[v, 1])) * 1e4), float(xpos[v, 0]), float(xpos[v, 1])))
    return [sites[str(nodes[v])] for v in cand[:count]]


# ---------------------------------------------------------------------------------------------
# Synthetic motions


def palate_contact_points(model: mujoco.MjModel, start: np.ndarray, geom: str = "maxilla",
                          clearance: float = 0.0, flex: str | None = "tongue") -> np.ndarray:
    """(n, 3) points where vertical rays from ``start`` (n, 3) first meet the bone of ``geom``, lowered
    by ``clearance`` (m).

    With ``flex`` (the default, "tongue"), the surface is the one that flex collides with: the first
    geom hit on the body of ``geom`` whose contype/conaffinity pair with the flex's (the contact slabs
    that follow the maxilla, up to 0.13 mm below its mesh under the tongue blade); without such geoms,
    or with ``flex=None``, the geom ``geom`` itself.
    """
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    if gid < 0:
        raise InputError(f"the model has no geom '{geom}' to raise the targets to")
    accept = {gid}
    fid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, flex) if flex else -1
    if fid >= 0:
        body = int(model.geom_bodyid[gid])
        ct, ca = int(model.flex_contype[fid]), int(model.flex_conaffinity[fid])
        coll = {g for g in range(model.ngeom) if int(model.geom_bodyid[g]) == body
                and (int(model.geom_conaffinity[g]) & ct or int(model.geom_contype[g]) & ca)}
        if coll:
            accept = coll
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    out = []
    geomid = np.zeros(1, np.int32)
    up = np.array([0.0, 0.0, 1.0])
    for p in np.asarray(start, float):
        # mj_ray over every geom group (None), then step past geoms that are not accepted
        origin = p.copy()
        hit = None
        for _ in range(32):
            dist = mujoco.mj_ray(model, d, origin, up, None, 1, -1, geomid)
            if dist < 0:
                break
            q = origin + dist * up
            if int(geomid[0]) in accept:
                hit = q
                break
            origin = q + 1e-6 * up
        if hit is None:
            raise InputError(f"no '{geom}' above the point {np.round(p, 4).tolist()}")
        out.append(hit - clearance * up)
    return np.array(out)


def ramp(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """0 before t0, linear to 1 at t1, 1 after."""
    if t1 <= t0:
        return (np.asarray(t) >= t0).astype(float)
    return np.clip((np.asarray(t, float) - t0) / (t1 - t0), 0.0, 1.0)
