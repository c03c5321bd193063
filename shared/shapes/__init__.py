"""Object shapes in canonical frames: procedural families per category and user meshes."""

from fsnet.shared.shapes.base import ObjectShape
from fsnet.shared.shapes.procedural import (
    SHAPE_FAMILIES,
    SPLITS,
    ShapeFamily,
    Split,
    instance_seed,
    make_procedural_shape,
    register_shape_family,
    seed_split,
)
from fsnet.shared.shapes.source import ShapeSource
from fsnet.shared.shapes.user import Units, UserMeshError, load_user_shape, load_user_shapes

__all__ = [
    "SHAPE_FAMILIES", "SPLITS", "ObjectShape", "ShapeFamily", "ShapeSource", "Split", "Units", "UserMeshError",
    "instance_seed", "load_user_shape", "load_user_shapes", "make_procedural_shape", "register_shape_family",
    "seed_split",
]
