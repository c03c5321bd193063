"""A second renderer, in NumPy, with no pyrender and no GL: every shape is its box, ray-cast exactly.

Objects are their tight boxes, distractors the boxes of their meshes' bounds, the table a flat box
at z = 0; each pixel shows the nearest hit of the ray through its centre. It is the analytic
reference of the label tests (test_render_labels.py) and the toy backend that shows
:class:`fsnet.shared.render.FrameRenderer` works with any :class:`fsnet.shared.render.Renderer`
(test_render_renderer.py).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fsnet.shared.geometry import make_transform
from fsnet.shared.render import RenderPasses, Scene, Silhouette, View
from fsnet.shared.render.regions import PixelRegion, canvas_region, image_region, object_region


def pixel_rays(K: np.ndarray, region: PixelRegion) -> np.ndarray:
    """(h, w, 3) ray directions through the pixel centres of ``region``, scaled to z = 1 (ray t = z-depth)."""
    v, u = np.mgrid[region.v0:region.v1, region.u0:region.u1].astype(np.float64)
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def ray_box_depth(T_cam_from_obj: np.ndarray, size_m: np.ndarray, K: np.ndarray,
                  region: PixelRegion) -> np.ndarray:
    """(h, w) z-depth of the first hit of each pixel ray of ``region`` with a box, 0 where it misses (slabs)."""
    R, t = T_cam_from_obj[:3, :3], T_cam_from_obj[:3, 3]
    origin = -R.T @ t
    direction = pixel_rays(K, region) @ R  # rows are R^T d
    half = np.asarray(size_m) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - origin) / direction, (half - origin) / direction
    t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (t_near <= t_far) & (t_near > 0)
    return np.where(hit, t_near, 0.0)


def _rgb8(rgb: tuple[float, ...]) -> np.ndarray:
    return np.round(255 * np.asarray(rgb[:3])).astype(np.uint8)


class BoxRenderer:
    """A :class:`fsnet.shared.render.Renderer` that draws every shape as its box."""

    def render(self, scene: Scene, view: View, silhouettes: bool = True,
               on_depth: Callable[[np.ndarray], None] | None = None) -> RenderPasses:
        intr = view.camera.intrinsics
        K, image = intr.matrix(), image_region(intr.height, intr.width)
        T_cam_from_world = view.camera.T_cam_from_world()
        # (instance id, pose, box size, colour) of everything that stands in the scene.
        boxes = [(obj.instance_id, T_cam_from_world @ obj.T_world_from_obj, obj.shape.size_m,
                  obj.material.base_color_rgba) for obj in scene.objects]
        for d in scene.distractors:
            centre = make_transform(np.eye(3), d.mesh.bounds.mean(axis=0))
            boxes.append((0, T_cam_from_world @ d.T_world_from_obj @ centre, d.mesh.extents,
                          d.material.base_color_rgba))
        if scene.table is not None:
            boxes.append((0, T_cam_from_world, (scene.table.side_m, scene.table.side_m, 0.0),
                          scene.table.material.base_color_rgba))
        nearest = np.full((intr.height, intr.width), np.inf)
        ids = np.zeros((intr.height, intr.width), dtype=np.uint8 if len(scene.objects) <= 255 else np.uint16)
        rgb = np.broadcast_to(_rgb8(scene.background_rgb), (intr.height, intr.width, 3)).copy()
        for instance_id, T_cam_from_box, size_m, colour in boxes:
            depth = ray_box_depth(T_cam_from_box, size_m, K, image)
            closer = (depth > 0) & (depth < nearest)
            nearest[closer], ids[closer], rgb[closer] = depth[closer], instance_id, _rgb8(colour)
        depth_m = np.where(np.isfinite(nearest), nearest, 0.0).astype(np.float32)
        if on_depth is not None:
            on_depth(depth_m)
        alone = None
        if silhouettes:
            alone = [self._silhouette(T_cam_from_box, size_m, K, intr.height, intr.width)
                     for _, T_cam_from_box, size_m, _ in boxes[:len(scene.objects)]]
        return RenderPasses(rgb=rgb, depth_m=depth_m, instance_ids=ids,
                            handle=np.zeros((intr.height, intr.width), dtype=bool), silhouettes=alone)

    @staticmethod
    def _silhouette(T_cam_from_obj: np.ndarray, size_m: np.ndarray, K: np.ndarray, height: int,
                    width: int) -> Silhouette:
        region = object_region(T_cam_from_obj, size_m, K, height, width).intersect(canvas_region(height, width))
        if region.is_empty():
            return Silhouette(region=PixelRegion(0, 0, 0, 0), mask=np.zeros((0, 0), dtype=bool))
        return Silhouette(region=region, mask=ray_box_depth(T_cam_from_obj, size_m, K, region) > 0)
