"""Synthetic motion folders: trimesh primitives moved by known rigid transforms and deformations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from converter.registration.rigid import Similarity


def blob(radii_mm=(45.0, 30.0, 20.0), subdivisions: int = 3, centre=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """A closed, asymmetric, bumpy ellipsoid (mm): no rotational symmetry, so a rigid fit is unique."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    u = np.asarray(s.vertices)
    bump = 1.0 + 0.12 * u[:, 0] * u[:, 1] + 0.08 * u[:, 2] ** 3 + 0.05 * np.sin(3 * u[:, 0])
    return u * np.asarray(radii_mm) * bump[:, None] + np.asarray(centre), np.asarray(s.faces, np.int64)


def motion_of(k: int) -> Similarity:
    """A known rigid motion of frame index k (mm): a few degrees and millimetres per frame."""
    rot = Rotation.from_rotvec(np.radians([1.5, -2.0, 3.0]) * k).as_matrix()
    return Similarity(rot, np.array([0.8, -0.5, 1.2]) * k, 1.0)


def squash(v: np.ndarray, k: int) -> np.ndarray:
    """A known affine deformation of frame index k (mm)."""
    a = np.eye(3) + k * np.array([[0.02, 0.01, 0.0], [0.0, -0.015, 0.01], [0.005, 0.0, 0.03]])
    return v @ a.T + np.array([0.3, 0.0, -0.2]) * k


def write_stl(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(v, f, process=False).export(str(path))


def write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(v, float).tolist()] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


TOML = """[motion]
name = "synthetic"
units = "{units}"
[frames]
rate = 10.0
count = 3
[surfaces]
pattern = "frames/{{frame:02d}}/{{organ}}.stl"
organs = ["jaw", "hyoid"]
[surfaces.files]
tongue = ["tongue/t1.obj", "tongue/t2.obj", "tongue/t3.obj"]
"""


@pytest.fixture
def make_motion(tmp_path):
    """Build the standard valid folder (3 frames at 10 fps; jaw and hyoid STL by pattern, moved
    rigidly by :func:`motion_of`; tongue OBJ by an explicit list, deformed by :func:`squash`), in
    ``scale`` units per mm (1: mm files, 1e-3: metres). Returns (folder, toml path)."""

    def make(units: str = "auto", scale: float = 1.0, extra: str = "") -> tuple[Path, Path]:
        jaw = blob((45.0, 30.0, 20.0))
        hyoid = blob((20.0, 14.0, 9.0), subdivisions=2, centre=(10.0, 0.0, -40.0))
        tongue = blob((32.0, 25.0, 22.0), centre=(-5.0, 0.0, 10.0))
        for k in range(3):
            tf = motion_of(k)
            write_stl(tmp_path / f"frames/{k + 1:02d}/jaw.stl", tf.apply(jaw[0]) * scale, jaw[1])
            write_stl(tmp_path / f"frames/{k + 1:02d}/hyoid.stl", tf.apply(hyoid[0]) * scale, hyoid[1])
            write_obj(tmp_path / f"tongue/t{k + 1}.obj", squash(tongue[0], k) * scale, tongue[1])
        toml = tmp_path / "motion.toml"
        toml.write_text(TOML.format(units=units) + extra)
        return tmp_path, toml

    return make
