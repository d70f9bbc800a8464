"""File-format readers for the ArtiSynth FRANK library.

Every reader returns values in the **file's own units** (callers convert to SI) and raises
:class:`converter.errors.FormatError` (naming file and line) for malformed input. Volume meshes come
back as :class:`VolumeMesh` in frankmj's node-order convention (see :mod:`converter.io.volume`).
"""

from converter.io.amira import read_landmarks
from converter.io.ansys import AnsysElements, classify_element, read_ansys_elements, read_ansys_mesh, read_ansys_nodes
from converter.io.apdl import ApdlAssignment, parse_assignments, read_face_muscles, read_fibers, read_muscle_elements
from converter.io.attach import AttachBlock, read_attach, read_index_list
from converter.io.points import read_points, read_transform
from converter.io.ql2 import QL2Muscle, read_ql2_attachments, read_ql2_fem, read_ql2_muscles
from converter.io.surface import SurfaceMesh, read_surface
from converter.io.tetgen import read_tetgen
from converter.io.ucd import read_ucd
from converter.io.volume import (
    CELL_NODES,
    CELL_TYPES,
    VolumeMesh,
    ids_to_indices,
    reoriented,
    signed_volumes,
    signed_volumes_sign,
)

__all__ = [
    "AnsysElements",
    "ApdlAssignment",
    "AttachBlock",
    "CELL_NODES",
    "CELL_TYPES",
    "QL2Muscle",
    "SurfaceMesh",
    "VolumeMesh",
    "classify_element",
    "ids_to_indices",
    "parse_assignments",
    "read_ansys_elements",
    "read_ansys_mesh",
    "read_ansys_nodes",
    "read_attach",
    "read_face_muscles",
    "read_fibers",
    "read_index_list",
    "read_landmarks",
    "read_muscle_elements",
    "read_points",
    "read_ql2_attachments",
    "read_ql2_fem",
    "read_ql2_muscles",
    "read_surface",
    "read_tetgen",
    "read_transform",
    "read_ucd",
    "reoriented",
    "signed_volumes",
    "signed_volumes_sign",
]
