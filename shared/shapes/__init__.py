"""Object shapes in canonical frames: procedural families for the six categories and user meshes."""

from shared.shapes.base import ObjectShape
from shared.shapes.procedural import SPLITS, Split, instance_seed, make_procedural_shape, seed_split
from shared.shapes.source import ShapeSource
from shared.shapes.user import Units, UserMeshError, load_user_shape, load_user_shapes

__all__ = [
    "SPLITS", "ObjectShape", "ShapeSource", "Split", "Units", "UserMeshError", "instance_seed",
    "load_user_shape", "load_user_shapes", "make_procedural_shape", "seed_split",
]
