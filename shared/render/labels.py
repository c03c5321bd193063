"""Per-object ground truth of a rendered view: pose, size, 2D box, visibility, mug handle.

CONVENTIONS
- Poses are ``T_cam_from_obj`` in the OpenCV camera frame (docs/conventions.md).
- ``bbox_xyxy`` is the tight box of the object's visible pixels, ``(u0, v0, u1 + 1, v1 + 1)``.
- ``visible_fraction = visible_pixels / silhouette_pixels``: the silhouette is the object
  rendered alone, counted on a canvas three times the image size (as BOP's ``visib_fract``),
  so parts cut off by the image border count as not visible.
- A mug's handle is visible when at least ``handle_min_pixels`` of its visible pixels are handle.

All labels come from the noise-free segmentation pass, never from the sensor-model depth.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fsnet.shared.categories import category_spec
from fsnet.shared.geometry.boxes import bbox_xyxy_from_mask
from fsnet.shared.messages import ObjectAnnotation
from fsnet.shared.render.regions import image_region, object_region
from fsnet.shared.render.renderer import RenderPasses, Silhouette
from fsnet.shared.render.scene import Camera, PlacedObject


def annotate_objects(objects: Sequence[PlacedObject], camera: Camera, passes: RenderPasses,
                     handle_min_pixels: int) -> list[ObjectAnnotation]:
    """One annotation per scene object, in scene order, visible or not.

    ``passes.silhouettes`` None means visibility was not measured: ``visible_fraction`` is
    then 1.0 for an object with a visible pixel and 0.0 otherwise (a throughput mode only).
    """
    intr = camera.intrinsics
    K = intr.matrix()
    T_cam_from_world = camera.T_cam_from_world()
    silhouettes: Sequence[Silhouette | None] = passes.silhouettes or [None] * len(objects)
    out = []
    for obj, silhouette in zip(objects, silhouettes, strict=True):
        T_cam_from_obj = T_cam_from_world @ obj.T_world_from_obj
        # Every visible pixel lies inside the projection of the object's box: look only there.
        region = object_region(T_cam_from_obj, obj.shape.size_m, K, intr.height, intr.width)
        region = region.intersect(image_region(intr.height, intr.width))
        visible = 0
        bbox = None
        handle_visible = None
        if not region.is_empty():
            mine = passes.instance_ids[region.slices()] == obj.instance_id
            visible = int(np.count_nonzero(mine))
            box = bbox_xyxy_from_mask(mine)
            if box is not None:
                bbox = [box[0] + region.u0, box[1] + region.v0, box[2] + region.u0, box[3] + region.v0]
            if category_spec(obj.shape.category).handle and obj.shape.handle_faces is not None:
                handle_px = int(np.count_nonzero(mine & passes.handle[region.slices()]))
                handle_visible = handle_px >= handle_min_pixels
        if silhouette is None:
            fraction = 1.0 if visible else 0.0
        else:
            alone = silhouette.pixel_count
            # Rasterising the crop and the full view can differ on a pixel whose centre lies
            # exactly on an edge; the fraction is capped at 1.
            fraction = min(1.0, visible / alone) if alone else 0.0
        out.append(ObjectAnnotation(
            instance_id=obj.instance_id, category=obj.shape.category, mesh_id=obj.shape.mesh_id,
            rotation=T_cam_from_obj[:3, :3].tolist(), translation_m=T_cam_from_obj[:3, 3].tolist(),
            size_m=np.asarray(obj.shape.size_m, dtype=np.float64).tolist(), bbox_xyxy=bbox,
            visible_fraction=fraction, visible_pixels=visible, handle_visible=handle_visible))
    return out


__all__ = ["annotate_objects"]
