"""Object/background labels of cropped points: from the instance mask, or from the 3D box.

``mask_labels`` reads the frame's instance mask at each point's pixel: exact where the mask is (rendered
frames). ``box_labels`` is the paper's relabelling and training's default (``SampleConfig.point_labels``);
on rendered frames it is wrong for about 10 % of the points (docs/data-pipeline.md).

After 2D box jitter, a crop holds object points the ground-truth crop held and new background
points it did not. Instead of re-running a mask, each point is labelled by geometry: it is an
object point when it lies inside the object's ground-truth 3D box, enlarged by a margin that
absorbs depth noise. This is the paper's relabelling (section 4) made independent of the 2D
regions: the yellow region's object points fall inside the box, the blue region's background
points fall outside it.

CONVENTIONS
- Points are camera-frame, metres. The pose is ``R_cam_from_obj``, ``t`` (docs/conventions.md):
  ``p_obj = R^T (p_cam - t)``; the box is centred at the object-frame origin with extents ``size_m``.
- A point is object (label 1) when ``|p_obj,i| <= size_m,i / 2 + margin_m`` for i = x, y, z, else
  background (label 0).
- Known limit: points of the support plane or of a touching object that lie within the margin of
  the box, and background seen through the box (e.g. under a mug handle), are labelled object.
"""

from __future__ import annotations

import numpy as np

OBJECT = 1
BACKGROUND = 0


def box_labels(points_cam_m: np.ndarray, rotation: np.ndarray, translation_m: np.ndarray,
               size_m: np.ndarray, margin_m: float) -> np.ndarray:
    """Object (1) / background (0) label of each point by the enlarged ground-truth 3D box.

    Args:
        points_cam_m: (N, 3) camera-frame points, metres.
        rotation: (3, 3) ``R_cam_from_obj``.
        translation_m: (3,) ``t_cam_from_obj``, metres (the box centre).
        size_m: (3,) box extents in the object frame, metres.
        margin_m: enlargement of every half-extent, metres (>= 0).
    Returns:
        (N,) int64 labels.
    """
    if margin_m < 0:
        raise ValueError(f"margin_m must be >= 0, got {margin_m}")
    points = np.asarray(points_cam_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_cam_m must be (N, 3), got {points.shape}")
    R = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation_m, dtype=np.float64)
    half = 0.5 * np.asarray(size_m, dtype=np.float64) + margin_m
    # Row-vector form of p_obj = R^T (p - t).
    points_obj = (points - t) @ R
    return np.all(np.abs(points_obj) <= half, axis=1).astype(np.int64)


def mask_labels(mask: np.ndarray, pixels_vu: np.ndarray, instance_id: int) -> np.ndarray:
    """Object (1) / background (0) label of each point by the instance mask at its pixel.

    Args:
        mask: (H, W) visible instance id per pixel.
        pixels_vu: (N, 2) int (row, column) of each point.
        instance_id: the object's id in ``mask``.
    Returns:
        (N,) int64 labels.
    """
    pixels = np.asarray(pixels_vu)
    return (np.asarray(mask)[pixels[:, 0], pixels[:, 1]] == instance_id).astype(np.int64)
