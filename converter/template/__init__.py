"""The FRANK-like template: typed parts, muscles, joints and attachments built from ArtiSynth files."""

from converter.template.frank import COMPONENTS, PRESETS, build_template, merge
from converter.template.model import (
    Anchor,
    Attachment,
    BodyPoint,
    CondylarGuide,
    EmbeddedPoint,
    ExciterGroup,
    FrameSpring,
    JawJoint,
    Ligament,
    MarkerSet,
    Material,
    Muscle,
    NodePoint,
    PartJoint,
    PeckLaw,
    Provenance,
    RigidPart,
    SkinSurface,
    SoftPart,
    SurfaceMesh,
    Template,
    UnilateralPlane,
    WorldPoint,
)

__all__ = [
    "COMPONENTS", "PRESETS", "build_template", "merge", "Anchor", "Attachment", "BodyPoint", "CondylarGuide",
    "EmbeddedPoint", "ExciterGroup", "FrameSpring", "JawJoint", "Ligament", "MarkerSet", "Material", "Muscle",
    "NodePoint", "PartJoint", "PeckLaw", "Provenance", "RigidPart", "SkinSurface", "SoftPart", "SurfaceMesh", "Template",
    "UnilateralPlane", "WorldPoint",
]
