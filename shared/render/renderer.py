"""What a renderer must do: the seam between the backend-free scene model and any rasteriser.

:class:`fsnet.shared.render.frames.FrameRenderer` takes any :class:`Renderer`; it is built by the
composition (services/render/service.py), never chosen in the core. pyrender through EGL
(shared/render/pyrender_backend.py) is the one implementation shipped.

A renderer takes a :class:`Scene` and a :class:`View` (shared/render/scene.py: world +Z up,
metres, OpenCV camera, pixel centres at integers) and returns the view's :class:`RenderPasses`,
H x W being ``view.camera.intrinsics`` (height, width):

============  =========  ===============  ====================================================
pass          shape      dtype            meaning
============  =========  ===============  ====================================================
rgb           (H, W, 3)  uint8            sRGB colour, sampled at pixel centres
depth_m       (H, W)     float32          noise-free z-depth in metres, 0 where no surface
instance_ids  (H, W)     uint8 / uint16   ``PlacedObject.instance_id`` of the visible surface,
                                          0 for table, distractors and background; uint8 when
                                          the scene has at most 255 objects, else uint16
handle        (H, W)     bool             True where the visible surface is a mug handle
                                          (``ObjectShape.handle_faces``)
silhouettes   list       Silhouette       per scene object, in scene order, its pixels
                                          rendered alone; None when not requested
============  =========  ===============  ====================================================

The labels (shared/render/labels.py) are read from these passes alone, so a renderer that gets
them right gets exact labels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fsnet.shared.render.regions import PixelRegion
from fsnet.shared.render.scene import Scene, View


@dataclass(frozen=True)
class Silhouette:
    """Pixels of one object rendered alone (no other object, table or distractor).

    Attributes:
        region: where ``mask`` lies in image pixel coordinates; may extend beyond the image, at
            most to the canvas of three times the image size (:func:`fsnet.shared.render.regions.canvas_region`).
        mask: (region.height, region.width) bool, True where the object covers the pixel centre.
    """

    region: PixelRegion
    mask: np.ndarray

    @property
    def pixel_count(self) -> int:
        return int(np.count_nonzero(self.mask))

    def in_image(self, height: int, width: int) -> np.ndarray:
        """(height, width) bool: the part of the silhouette inside the image."""
        out = np.zeros((height, width), dtype=bool)
        inside = self.region.intersect(PixelRegion(0, 0, width, height))
        if not inside.is_empty():
            r = self.region
            rows = slice(inside.v0 - r.v0, inside.v1 - r.v0)
            out[inside.slices()] = self.mask[rows, inside.u0 - r.u0:inside.u1 - r.u0]
        return out


@dataclass(frozen=True)
class RenderPasses:
    """What one view renders to; the table in the module docstring gives every shape and dtype."""

    rgb: np.ndarray
    depth_m: np.ndarray
    instance_ids: np.ndarray
    handle: np.ndarray
    silhouettes: list[Silhouette] | None


class Renderer(Protocol):
    """Anything that renders a view of a scene into :class:`RenderPasses`."""

    def render(self, scene: Scene, view: View, silhouettes: bool = True,
               on_depth: Callable[[np.ndarray], None] | None = None) -> RenderPasses:
        """Render ``scene`` seen in ``view``; with ``silhouettes``, also each object alone.

        ``on_depth(depth_m)``, when given, must be called once with the pass's ``depth_m`` as soon
        as it exists: the frame renderer starts the sensor model on it while the rest renders.
        """
        ...


__all__ = ["RenderPasses", "Renderer", "Silhouette"]
