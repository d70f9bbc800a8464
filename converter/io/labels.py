"""Reader for NIfTI label volumes (``.nii``, ``.nii.gz``) and the marching-cubes surface of one label.

A label volume holds one integer per voxel: 0 is the background, every other value an organ (or
structure) id. Surfaces come from scikit-image's marching cubes at level 0.5 of the label's mask
(padded by one voxel, so a label touching the volume's edge gives a closed surface), mapped through
the volume's affine (voxel index -> world, in the affine's units: normally mm) with the winding
flipped where the affine mirrors, so that closed surfaces face outward.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from converter.errors import FormatError

__all__ = ["LabelVolume", "label_mesh", "read_label_volume"]

SPATIAL_UNITS: dict[str, float] = {"meter": 1.0, "mm": 1e-3, "micron": 1e-6}
"""Metres per unit of the NIfTI header's spatial unit codes (``unknown`` is not listed)."""


@dataclass(frozen=True)
class LabelVolume:
    """A 3-D label array ``data`` (I, J, K), the voxel-to-world ``affine`` (4, 4), the metres per
    world unit the header declares (``None`` when it says "unknown") and the ``source`` file."""

    data: np.ndarray
    affine: np.ndarray
    metres: float | None
    source: str

    def labels(self) -> list[int]:
        """The labels present, background (0) excluded, ascending."""
        return [int(x) for x in np.unique(self.data) if x != 0]


def read_label_volume(path: str | Path) -> LabelVolume:
    """Read a NIfTI label volume. :class:`FormatError` naming the file if nibabel cannot read it,
    it is not 3-D, its values are not whole numbers or its affine is singular or not finite."""
    import nibabel as nib

    path = Path(path)
    try:
        img = nib.load(str(path))
        data = np.asarray(img.dataobj)
        unit = img.header.get_xyzt_units()[0] if hasattr(img.header, "get_xyzt_units") else "unknown"
    except Exception as exc:  # nibabel raises many types for malformed files
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise FormatError(path, f"cannot read label volume: {text}") from None
    if data.ndim != 3:
        raise FormatError(path, f"label volume must be 3-D, has shape {data.shape}")
    if not np.issubdtype(data.dtype, np.integer):
        if not np.isfinite(data).all() or not np.array_equal(data, np.round(data)):
            raise FormatError(path, "label volume values must be whole numbers (label ids)")
        data = data.astype(np.int64)
    affine = np.asarray(img.affine, float)
    if not np.isfinite(affine).all() or abs(np.linalg.det(affine[:3, :3])) < 1e-300:
        raise FormatError(path, "label volume affine is singular or not finite")
    return LabelVolume(data, affine, SPATIAL_UNITS.get(unit), str(path))


def label_mesh(volume: LabelVolume, label: int) -> tuple[np.ndarray, np.ndarray]:
    """Marching-cubes triangles of ``label``: vertices (V, 3) in the volume's world units, faces
    (F, 3). :class:`FormatError` if the label is absent."""
    from skimage.measure import marching_cubes

    mask = volume.data == label
    if not mask.any():
        raise FormatError(volume.source, f"label {label} is absent from the volume (labels present: {volume.labels()[:12]})")
    verts, faces, _, _ = marching_cubes(np.pad(mask.astype(np.float32), 1), level=0.5)
    verts = verts - 1.0
    aff = volume.affine
    world = verts @ aff[:3, :3].T + aff[:3, 3]
    if np.linalg.det(aff[:3, :3]) < 0:
        faces = faces[:, ::-1]
    return world, np.asarray(faces, np.int64)
