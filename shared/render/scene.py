"""The backend-free scene model: what is on the table, where the camera is, how it is lit.

Nothing here knows about pyrender or OpenGL; renderers are adapters that read these objects
(the :class:`fsnet.shared.render.renderer.Renderer` protocol; shared/render/pyrender_backend.py).
A :class:`Scene` is the static world (table, objects, distractors); a :class:`View` is one
camera pose with its lighting. A BOP scene is one ``Scene`` seen in several ``View``s.

CONVENTIONS
- World frame: right-handed, **+Z up**, metres; the table top is the plane z = 0 and the
  placement area is centred on the origin.
- Object poses are ``T_world_from_obj`` (4x4, float64) of the object's canonical frame
  (docs/conventions.md: origin at the tight box centre, +Y up in the object frame).
- The camera pose ``T_world_from_cam`` is in the OpenCV camera convention (x right, y down,
  z forward), like every camera in this code base.
- Colours are linear RGB(A) in [0, 1]; intensities are pyrender's units (W/m^2 for
  directional lights, candela for point and spot lights).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import trimesh

from fsnet.shared.geometry.transforms import invert_transform
from fsnet.shared.messages import Intrinsics
from fsnet.shared.shapes.base import ObjectShape


@dataclass(frozen=True)
class Material:
    """A PBR material: ``base_color_rgba`` (4,) in [0, 1], ``metallic`` and ``roughness`` in [0, 1]."""

    base_color_rgba: tuple[float, float, float, float]
    metallic: float = 0.0
    roughness: float = 0.6


@dataclass(frozen=True, eq=False)
class PlacedObject:
    """An annotated object instance standing on the table.

    Attributes:
        shape: the instance's mesh and facts (canonical frame).
        instance_id: value of its pixels in the instance mask, >= 1, unique in the scene.
        T_world_from_obj: (4, 4) float64 pose of the canonical frame in the world.
        material: its surface.
    """

    shape: ObjectShape
    instance_id: int
    T_world_from_obj: np.ndarray
    material: Material


@dataclass(frozen=True, eq=False)
class Distractor:
    """An unannotated clutter shape: it occludes objects and is 0 in the instance mask.

    ``mesh`` is in its own frame (metres), ``mesh_id`` a stable cache key for it.
    """

    mesh_id: str
    mesh: trimesh.Trimesh
    T_world_from_obj: np.ndarray
    material: Material


@dataclass(frozen=True, eq=False)
class Table:
    """The support plane: a square of side ``side_m`` at z = 0 with a tiled texture.

    Attributes:
        side_m: edge length of the square, centred on the world origin.
        texture_rgb: (T, T, 3) uint8 texture image, tiled ``tiles`` times along each edge.
        tiles: how many times the texture repeats across the table.
        material: tint (multiplies the texture), metallic and roughness.
    """

    side_m: float
    texture_rgb: np.ndarray
    tiles: float
    material: Material


@dataclass(frozen=True)
class Light:
    """A light. ``T_world_from_light`` points the light's -Z axis along its direction (pyrender's rule)."""

    kind: Literal["directional", "point", "spot"]
    color_rgb: tuple[float, float, float]
    intensity: float
    T_world_from_light: np.ndarray
    spot_outer_cone_rad: float = 0.6


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera: intrinsics (OpenCV pixel convention) and ``T_world_from_cam`` (OpenCV axes)."""

    intrinsics: Intrinsics
    T_world_from_cam: np.ndarray

    def T_cam_from_world(self) -> np.ndarray:
        """(4, 4) float64 inverse of the camera pose."""
        return invert_transform(self.T_world_from_cam)


@dataclass(frozen=True, eq=False)
class Scene:
    """The static world: a table with annotated objects and distractors on it.

    ``background_rgb`` is the colour where no surface is hit (beyond the table).
    """

    table: Table | None
    objects: list[PlacedObject]
    distractors: list[Distractor] = field(default_factory=list)
    background_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class View:
    """One picture of a scene: the camera and the lighting at that moment."""

    camera: Camera
    lights: list[Light]
    ambient_rgb: tuple[float, float, float] = (0.2, 0.2, 0.2)


__all__ = ["Camera", "Distractor", "Light", "Material", "PlacedObject", "Scene", "Table", "View"]
