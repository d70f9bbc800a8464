"""Synthetic subjects with a known answer: the template's organ surfaces deformed by a smooth random
warp ``W`` (a sum of Gaussian radial displacements), then moved by a known similarity ``G`` and
written in a chosen unit, optionally cropped by a plane (partial geometry) and with vertex noise.

The true subject position of a template point ``x`` (m, subject frame) is ``G(W(x))``; the
registration's output frame is the subject frame moved rigidly by the estimated alignment, so a
test compares registered nodes with ``alignment.subject_to_frame()(G(W(x)))`` (see
:meth:`SyntheticSubject.truth`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from converter.registration.rigid import Similarity
from converter.subject.manifest import UNITS
from converter.subject.parts import PartGeometry, compact

FloatArray = np.ndarray


@dataclass(frozen=True)
class Warp:
    """``W(x) = x + sum_k a_k exp(-|x - c_k|^2 / (2 sigma^2))`` with centres ``centres`` (K, 3) m,
    amplitudes ``amplitudes`` (K, 3) m and width ``sigma`` m."""

    centres: FloatArray
    amplitudes: FloatArray
    sigma: float

    def __call__(self, x: FloatArray) -> FloatArray:
        x = np.asarray(x, float)
        d2 = np.sum((x[:, None, :] - self.centres[None]) ** 2, axis=2)
        return x + np.exp(-d2 / (2 * self.sigma**2)) @ self.amplitudes

    @staticmethod
    def random(points: FloatArray, amplitude: float, sigma: float, count: int, rng: np.random.Generator) -> "Warp":
        """Random centres inside the bounding box of ``points``; each amplitude component uniform in
        +-``amplitude`` (m). Injective when ``amplitude * count`` is well below ``sigma``."""
        lo, hi = points.min(axis=0), points.max(axis=0)
        c = lo + rng.random((count, 3)) * (hi - lo)
        return Warp(c, rng.uniform(-amplitude, amplitude, (count, 3)), sigma)


@dataclass
class SyntheticSubject:
    """A written synthetic subject: its ``toml``, the ``warp``, the similarity ``similarity``
    (template metres -> subject metres), the file ``unit`` and the organs written."""

    toml: Path
    warp: Warp
    similarity: Similarity
    unit: str
    organs: tuple[str, ...]
    cropped: dict[str, float] = field(default_factory=dict)

    def truth(self, nodes: FloatArray, frame: Similarity) -> FloatArray:
        """True positions (m) of template points ``nodes`` in an output frame (``frame``: subject
        metres -> output frame, e.g. :meth:`Alignment.subject_to_frame`)."""
        return frame.apply(self.similarity.apply(self.warp(nodes)))


def _write_obj(path: Path, v: FloatArray, f: np.ndarray) -> None:
    with open(path, "w", encoding="ascii") as fh:
        fh.write("# frankmj synthetic subject\n")
        np.savetxt(fh, v, fmt="v %.9g %.9g %.9g")
        np.savetxt(fh, f + 1, fmt="f %d %d %d")


def make_synthetic_subject(
    parts: dict[str, PartGeometry],
    folder: str | Path,
    organs: tuple[str, ...] = ("jaw", "hyoid"),
    template: str = "jaw_hyoid",
    seed: int = 0,
    amplitude: float = 0.002,
    sigma: float = 0.03,
    centres: int = 6,
    rotation_deg: float | None = None,
    translation: float = 0.05,
    scale: float = 1.05,
    unit: str = "mm",
    crop: dict[str, float] | None = None,
    noise: float = 0.0,
    settings: str = "fast",
    declare_units: bool = False,
    flip: tuple[str, ...] = (),
    extra: dict[str, float] | None = None,
) -> SyntheticSubject:
    """Write a synthetic subject folder (OBJ per organ + ``subject.toml``) and return its truth.

    ``rotation_deg`` None: a uniformly random rotation; otherwise about a random axis by that angle.
    ``translation`` (m) is the norm of the random translation. ``crop[organ] = f`` keeps the
    triangles whose centroids lie below the fraction ``f`` of the organ's extent along its first
    principal axis (the organ is then declared partial). ``noise`` is the vertex noise (m, s.d.).
    Organs in ``flip`` are written with reversed winding. ``extra[organ] = r`` adds anatomy the
    template lacks: a sphere of radius ``r`` (m) beside the organ, in the same file (then partial).
    """
    rng = np.random.default_rng(seed)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    allp = np.concatenate([parts[o].nodes[np.unique(parts[o].surface)] for o in organs])
    warp = Warp.random(allp, amplitude, sigma, centres, rng)
    if rotation_deg is None:
        rot = Rotation.random(random_state=seed).as_matrix()
    else:
        axis = rng.normal(size=3)
        rot = Rotation.from_rotvec(np.deg2rad(rotation_deg) * axis / np.linalg.norm(axis)).as_matrix()
    direction = rng.normal(size=3)
    t = translation * direction / np.linalg.norm(direction)
    centre = allp.mean(axis=0)
    sim = Similarity(rot, t + centre - scale * centre @ rot.T, scale)
    per_unit = UNITS[unit]
    lines = ["# synthetic subject (frankmj.subject.synthetic)", "[subject]", f'name = "synthetic{seed}"',
             f'units = "{unit if declare_units else "auto"}"', f'template = "{template}"', "", "[registration]", f'settings = "{settings}"', ""]
    cropped: dict[str, float] = {}
    for o in organs:
        v, f = compact(parts[o].nodes, parts[o].surface)
        w = sim.apply(warp(v))
        geometry = "complete"
        if crop and o in crop:
            from converter.registration.rigid import principal_frame

            c, axes = principal_frame(v)
            u = (v - c) @ axes[:, 0]
            cut = u.min() + crop[o] * np.ptp(u)
            f = f[u[f].mean(axis=1) <= cut]
            w, f = compact(w, f)
            geometry = "partial"
            cropped[o] = crop[o]
        if extra and o in extra:
            from converter.registration.shapes import sphere_surface

            r = extra[o]
            lo, hi = w.min(axis=0), w.max(axis=0)
            sv, sf = sphere_surface(r, (hi[0] + 2.0 * r, 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])), 3)
            f = np.vstack([f, np.asarray(sf) + len(w)])
            w = np.vstack([w, sv])
            geometry = "partial"
        if noise > 0:
            w = w + rng.normal(scale=noise, size=w.shape)
        if o in flip:
            f = f[:, ::-1]
        _write_obj(folder / f"{o}.obj", w / per_unit, f)
        lines += [f"[organs.{o}]", f'surface = "{o}.obj"', f'geometry = "{geometry}"', ""]
    toml = folder / "subject.toml"
    toml.write_text("\n".join(lines), encoding="utf-8")
    return SyntheticSubject(toml, warp, sim, unit, tuple(organs), cropped)
