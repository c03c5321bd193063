"""The 3D IoU of the public NOCS evaluation code, reproduced with its bug, for comparison with published tables.

CONVENTIONS
- Poses are ``R_cam_from_obj`` (3, 3) and ``t`` (3,) in metres, sizes (3,) in metres.
- The corners are those of shared/geometry/boxes.py; the NOCS code lists them in another order,
  which does not change its result (see below).

What the public code (NOCS ``utils.compute_3d_iou_new``, copied into SPD, SGPA, GPV-Pose and most
category-level repositories) does: transform the 8 box corners into the camera frame as a
(3, 8) array, then take ``amax``/``amin`` over **axis 0**. It meant the axis-aligned box of the
corners (min/max over the 8 corners, per coordinate, axis 1). With axis 0 it instead takes, for
each corner ``k``, the largest and smallest of its own three coordinates, ``hi_k = max(x_k, y_k, z_k)``
and ``lo_k = min(x_k, y_k, z_k)``, and returns

    I = prod_k max(0, min(hi1_k, hi2_k) - max(lo1_k, lo2_k))   (0 if any factor is negative)
    IoU_legacy = I / (prod_k (hi1_k - lo1_k) + prod_k (hi2_k - lo2_k) - I)

a ratio of products of 8 lengths that pairs corner ``k`` of one box with corner ``k`` of the other.
It is 1 for identical boxes, but otherwise it depends on where the boxes are in the camera frame,
not only on how they overlap. For boxes in front of the camera ``hi_k`` is usually ``z_k``; for an
object left of the image centre (every corner with ``x_k < y_k < z_k``) ``lo_k`` is ``x_k``, so a
shift along the camera's y axis changes no ``hi_k`` or ``lo_k`` and the legacy IoU stays exactly 1,
whatever the true overlap. Permuting the corner order permutes the 8 factors of each product alike, so the order
does not matter.

For a symmetric object the code spins the *prediction* about its Y axis in 20 steps of 18 degrees
over the full turn and keeps the maximum; :func:`nocs_legacy_iou` does the same.

:func:`camera_aabb_iou` is the fix that several later repositories ship (VI-Net's CATRE-style
``axis=1``): the IoU of the two axis-aligned boxes of the corners in the camera frame. It is a
real IoU, but of the camera-axis-aligned hulls, not of the oriented boxes; it is given for
comparison with papers that report it.
"""

from __future__ import annotations

import functools

import numpy as np

from fsnet.shared.evaluation.symmetric_iou import y_rotation
from fsnet.shared.geometry.boxes import box_corners_cam

#: Number of spins of the prediction about Y in the NOCS code, over the full turn.
NOCS_SYMMETRY_STEPS = 20


def _corner_arrays(rotations: np.ndarray, translation_m: np.ndarray, size_m: np.ndarray) -> np.ndarray:
    """Box corners as the NOCS code holds them, one (3, 8) array per rotation: (S, 3, 8) for (S, 3, 3)
    rotations, one column per corner, camera frame."""
    return np.swapaxes(box_corners_cam(rotations, translation_m, size_m), -1, -2)


def _minmax_ious(corners_a: np.ndarray, corners_b: np.ndarray, axis: int) -> np.ndarray:
    """``asymmetric_3d_iou`` of the NOCS code between each (3, 8) array of ``corners_a`` (S, 3, 8) and
    ``corners_b`` (3, 8), min/max taken over ``axis`` of the (3, 8) array; (S,)."""
    a_max, a_min = corners_a.max(axis=axis + 1), corners_a.min(axis=axis + 1)
    b_max, b_min = corners_b.max(axis=axis), corners_b.min(axis=axis)
    overlap = np.minimum(a_max, b_max) - np.maximum(a_min, b_min)
    inter = np.where(overlap.min(axis=-1) < 0, 0.0, np.prod(overlap, axis=-1))
    union = np.prod(a_max - a_min, axis=-1) + np.prod(b_max - b_min) - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


@functools.cache
def _spins(steps: int) -> np.ndarray:
    """(steps, 3, 3): the NOCS code's rotations about Y, ``2 pi i / steps``."""
    spins = np.stack([y_rotation(2 * np.pi * i / steps) for i in range(steps)])
    spins.flags.writeable = False
    return spins


def _spun_max(rotation_pred: np.ndarray, translation_pred_m: np.ndarray, size_pred_m: np.ndarray,
              corners_gt: np.ndarray, symmetric: bool, axis: int) -> float:
    steps = NOCS_SYMMETRY_STEPS if symmetric else 1
    rotations = np.asarray(rotation_pred, np.float64) @ _spins(steps)
    return float(_minmax_ious(_corner_arrays(rotations, translation_pred_m, size_pred_m), corners_gt, axis).max())


def nocs_legacy_iou(rotation_pred: np.ndarray, translation_pred_m: np.ndarray, size_pred_m: np.ndarray,
                    rotation_gt: np.ndarray, translation_gt_m: np.ndarray, size_gt_m: np.ndarray,
                    symmetric: bool) -> float:
    """The NOCS code's 3D IoU, bug included (min/max over axis 0 of the (3, 8) corner array).

    Args:
        rotation_pred, rotation_gt: (3, 3) ``R_cam_from_obj``.
        translation_pred_m, translation_gt_m: (3,) box centres, camera frame, metres.
        size_pred_m, size_gt_m: (3,) box extents, metres.
        symmetric: spin the prediction about Y in 20 steps and keep the maximum, as NOCS does for
            bottle, bowl, can and a mug with its handle hidden.
    Returns:
        The legacy IoU value (not a true IoU; see the module docstring).
    """
    corners_gt = _corner_arrays(rotation_gt, translation_gt_m, size_gt_m)
    return _spun_max(rotation_pred, translation_pred_m, size_pred_m, corners_gt, symmetric, axis=0)


def camera_aabb_iou(rotation_pred: np.ndarray, translation_pred_m: np.ndarray, size_pred_m: np.ndarray,
                    rotation_gt: np.ndarray, translation_gt_m: np.ndarray, size_gt_m: np.ndarray,
                    symmetric: bool) -> float:
    """IoU of the camera-axis-aligned boxes of the corners (the ``axis=1`` fix), same spin rule as NOCS.

    Arguments as in :func:`nocs_legacy_iou`.
    """
    corners_gt = _corner_arrays(rotation_gt, translation_gt_m, size_gt_m)
    return _spun_max(rotation_pred, translation_pred_m, size_pred_m, corners_gt, symmetric, axis=1)
