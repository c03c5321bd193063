"""Analytic RGB-D frames of boxes standing on a plane: exact labels without a renderer.

Each object is its own tight box, so its depth, mask and 3D box are known in closed form; the data
path tests, the trainer's smoke tests and the data benchmarks use these frames where a rendered
frame would add a renderer dependency but no information.

CONVENTIONS
- Camera frame OpenCV, metres; pixel (u, v) centre at integer coordinates; depth is z-depth
  (docs/conventions.md). The ray of pixel (u, v) is ``r = ((u - cx) / fx, (v - cy) / fy, 1)``, so
  the ray parameter of a hit is its z-depth.
- World frame of a table scene: the table is the plane y_w = 0, +Y_w up; objects stand on it with
  their canonical +Y along +Y_w (upright) and a random yaw about it.
- ``visible_fraction`` counts the object's pixels alone inside the image (truncation not counted).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fsnet.shared.categories import CATEGORIES, Category, category_spec, mean_size_m
from fsnet.shared.geometry import bbox_xyxy_from_mask, pixel_grid
from fsnet.shared.messages.common import Intrinsics
from fsnet.shared.messages.frame import Frame, FrameMeta, ObjectAnnotation, make_frame


@dataclass(frozen=True)
class BoxObject:
    """A box-shaped object: its category label and pose.

    Attributes:
        category: the label it carries (the shape is always its box).
        size_m: (3,) extents, object frame, metres.
        rotation: (3, 3) ``R_cam_from_obj``.
        translation_m: (3,) box centre in the camera frame, metres.
    """

    category: Category
    size_m: np.ndarray
    rotation: np.ndarray
    translation_m: np.ndarray


def render_boxes(intrinsics: Intrinsics, boxes: Sequence[BoxObject], plane: tuple[np.ndarray, float] | None,
                 rng: np.random.Generator | None = None, depth_noise_m: float = 0.0, seq: int = 0) -> Frame:
    """Ray-cast boxes (and an optional plane) into a frame with exact annotations.

    Args:
        intrinsics: the camera.
        boxes: the objects; instance ids are 1, 2, ... in this order.
        plane: ``(normal_cam, offset_m)`` of the plane ``n . p = offset`` in the camera frame, or None.
        rng: source of the depth noise (needed when ``depth_noise_m > 0``).
        depth_noise_m: standard deviation of Gaussian noise added to every valid depth, metres.
        seq: the frame's sequence number.
    Returns:
        A frame with float32 depth (0 where no surface), uint8 mask and one annotation per box.
    """
    shape = (intrinsics.height, intrinsics.width)
    ray_xy = (pixel_grid(*shape) - (intrinsics.cx, intrinsics.cy)) / (intrinsics.fx, intrinsics.fy)
    rays = np.concatenate([ray_xy, np.ones(shape + (1,))], axis=-1)
    hits = [_ray_box_depth(rays, box) for box in boxes]
    if plane is not None:
        hits.append(_ray_plane_depth(rays, *plane))
    depth = np.full(rays.shape[:2], np.inf)
    mask = np.zeros(rays.shape[:2], dtype=np.uint8)
    for index, hit in enumerate(hits):
        nearer = hit < depth
        depth[nearer] = hit[nearer]
        mask[nearer] = index + 1 if index < len(boxes) else 0
    depth[~np.isfinite(depth)] = 0.0
    if depth_noise_m > 0:
        if rng is None:
            raise ValueError("depth noise needs an rng")
        valid = depth > 0
        depth[valid] += rng.normal(0.0, depth_noise_m, size=int(valid.sum()))
    objects = [_annotation(k + 1, box, mask, np.isfinite(hit))
               for k, (box, hit) in enumerate(zip(boxes, hits[:len(boxes)], strict=True))]
    meta = FrameMeta(source_id="analytic", seq=seq, stamp_ns=0, intrinsics=intrinsics, objects=objects)
    rgb = np.zeros((intrinsics.height, intrinsics.width, 3), dtype=np.uint8)
    return make_frame(meta, rgb, depth.astype(np.float32), mask)


def table_scene(intrinsics: Intrinsics, rng: np.random.Generator, n_objects: int = 3,
                categories: Sequence[Category] = CATEGORIES, distance_m: float = 0.8,
                elevation_deg: float = 40.0, depth_noise_m: float = 0.0, seq: int = 0) -> Frame:
    """A table seen from above at an angle, with upright boxes of mean-ish category sizes on it.

    Args:
        intrinsics: the camera.
        rng: randomness of categories, sizes (0.8-1.2 x the mean), positions and yaws.
        n_objects: boxes on the table (placed on a ring of 0.12 m spacing so they never overlap).
        categories: categories to draw from.
        distance_m: camera distance from the table point it looks at, metres.
        elevation_deg: camera elevation above the table plane, degrees.
        depth_noise_m: Gaussian depth noise, metres.
        seq: the frame's sequence number.
    """
    R_cam_from_world, t_cam_from_world = _look_at_origin(distance_m, np.radians(elevation_deg))
    boxes = []
    for k in range(n_objects):
        category = categories[int(rng.integers(len(categories)))]
        size = mean_size_m(category) * rng.uniform(0.8, 1.2, size=3)
        # Objects on a circle around the look-at point, far enough apart for any two mean sizes.
        angle = 2 * np.pi * k / max(n_objects, 1) + rng.uniform(-0.2, 0.2)
        radius = 0.0 if n_objects == 1 else 0.12 + 0.04 * n_objects
        centre_world = np.array([radius * np.cos(angle), size[1] / 2, radius * np.sin(angle)])
        yaw = rng.uniform(-np.pi, np.pi)
        cos, sin = np.cos(yaw), np.sin(yaw)
        R_world_from_obj = np.array([[cos, 0, sin], [0, 1, 0], [-sin, 0, cos]])
        boxes.append(BoxObject(category=category, size_m=size, rotation=R_cam_from_world @ R_world_from_obj,
                               translation_m=R_cam_from_world @ centre_world + t_cam_from_world))
    # The table y_w = 0 in camera coordinates: normal R e_y, offset n . t.
    normal = R_cam_from_world[:, 1]
    plane = (normal, float(normal @ t_cam_from_world))
    return render_boxes(intrinsics, boxes, plane, rng=rng, depth_noise_m=depth_noise_m, seq=seq)


def _look_at_origin(distance_m: float, elevation_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """``R_cam_from_world``, ``t_cam_from_world`` of a camera looking at the world origin from +Z_w."""
    centre = distance_m * np.array([0.0, np.sin(elevation_rad), np.cos(elevation_rad)])
    forward = -centre / np.linalg.norm(centre)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R_world_from_cam = np.stack([right, down, forward], axis=1)
    R_cam_from_world = R_world_from_cam.T
    return R_cam_from_world, -R_cam_from_world @ centre


def _ray_box_depth(rays: np.ndarray, box: BoxObject) -> np.ndarray:
    """z-depth (H, W) of the first hit of each ray with the box, inf where it misses (slab method)."""
    R = np.asarray(box.rotation, dtype=np.float64)
    t = np.asarray(box.translation_m, dtype=np.float64)
    origin_obj = -R.T @ t
    dirs_obj = rays @ R
    half = 0.5 * np.asarray(box.size_m, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - origin_obj) / dirs_obj
        t2 = (half - origin_obj) / dirs_obj
    t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (t_near <= t_far) & (t_near > 0)
    return np.where(hit, t_near, np.inf)


def _ray_plane_depth(rays: np.ndarray, normal: np.ndarray, offset_m: float) -> np.ndarray:
    """z-depth (H, W) of each ray's hit with the plane ``n . p = offset``, inf where it misses."""
    with np.errstate(divide="ignore", invalid="ignore"):
        z = offset_m / (rays @ np.asarray(normal, dtype=np.float64))
    return np.where(np.isfinite(z) & (z > 0), z, np.inf)


def _annotation(instance_id: int, box: BoxObject, mask: np.ndarray, alone: np.ndarray) -> ObjectAnnotation:
    visible = mask == instance_id
    n_alone = int(alone.sum())
    bbox = bbox_xyxy_from_mask(visible)
    return ObjectAnnotation(
        instance_id=instance_id, category=box.category, mesh_id=f"analytic/box/{instance_id:06d}",
        rotation=np.asarray(box.rotation, dtype=np.float64).tolist(),
        translation_m=np.asarray(box.translation_m, dtype=np.float64).tolist(),
        size_m=np.asarray(box.size_m, dtype=np.float64).tolist(),
        bbox_xyxy=None if bbox is None else list(bbox),
        visible_fraction=int(visible.sum()) / n_alone if n_alone else 0.0,
        visible_pixels=int(visible.sum()),
        handle_visible=True if category_spec(box.category).handle else None)
