"""Per-object pose and size errors of one prediction against its ground truth.

CONVENTIONS
- Poses are camera-from-object: ``R`` (3, 3) proper rotation, ``t`` (3,) the box centre in the
  camera frame, metres; sizes (3,) are the tight-box extents along the object X, Y, Z, metres
  (docs/conventions.md). Errors are reported in degrees and centimetres (``*_deg``, ``*_cm``).
- Symmetric objects (bottle, bowl, can; a mug only when its handle is not visible,
  :func:`fsnet.shared.categories.is_symmetric`) are symmetric about their +Y axis: their rotation error
  is the angle between the Y axes and their IoU is the maximum over spins about Y.

Definitions (docs/evaluation.md gives the equations):
- ``rot_err_deg``: geodesic angle of ``R_pred^T R_gt``; for a symmetric object, the angle between
  ``R_pred[:, 1]`` and ``R_gt[:, 1]``.
- ``trans_err_cm``: ``100 * |t_pred - t_gt|``.
- ``size_err_cm``: mean over the three axes of ``100 * |s_pred - s_gt|``; ``size_rel_err``: mean over
  the axes of ``|s_pred - s_gt| / s_gt``. Extents are compared axis by axis in the canonical frame,
  also for symmetric objects: a body of revolution has ``sx = sz``, and a mug keeps its canonical
  frame (handle toward +X) whether or not the handle is visible.
- ``iou_3d``: exact IoU of the oriented boxes (symmetric maximum where symmetric);
  ``iou_3d_legacy``: the NOCS code's value, bug included; ``iou_3d_aabb``: the camera-axis-aligned fix.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from fsnet.shared.categories import check_category, is_symmetric
from fsnet.shared.evaluation.box_iou import box_iou_3d
from fsnet.shared.evaluation.legacy_iou import camera_aabb_iou, nocs_legacy_iou
from fsnet.shared.evaluation.symmetric_iou import SWEEP_STEP_DEG, symmetric_box_iou_3d
from fsnet.shared.geometry.rotations import is_rotation_matrix, rotation_error_deg


@dataclass(frozen=True)
class ObjectErrors:
    """The errors of one ground-truth object. A missing prediction has ``missing=True``, infinite
    errors and zero IoUs, so that it fails every threshold."""

    category: str
    symmetric: bool
    rot_err_deg: float
    trans_err_cm: float
    size_err_cm: float
    size_rel_err: float
    iou_3d: float
    iou_3d_legacy: float
    iou_3d_aabb: float
    score: float = 1.0
    missing: bool = False
    key: str | None = None

    def to_json(self) -> dict:
        """A JSON-able dict; infinite errors of a missing prediction become None."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


def object_symmetric(category: str, handle_visible: bool | None = None) -> bool:
    """Whether an object is evaluated as symmetric about Y; an unknown ``handle_visible`` (None) counts as visible.

    None is what annotations carry for every category but mug; the NOCS code likewise treats a
    mug's handle as visible unless the annotation says otherwise.
    """
    return is_symmetric(category, handle_visible=handle_visible is not False)


def translation_error_cm(translation_pred_m: np.ndarray, translation_gt_m: np.ndarray) -> float:
    """Euclidean distance between the two box centres (3,) in metres, returned in centimetres."""
    diff = np.asarray(translation_pred_m, np.float64) - np.asarray(translation_gt_m, np.float64)
    return 100.0 * float(np.linalg.norm(diff))


def size_errors(size_pred_m: np.ndarray, size_gt_m: np.ndarray) -> tuple[float, float]:
    """``(size_err_cm, size_rel_err)``: mean absolute extent error (cm) and mean relative error, sizes (3,) in m."""
    pred, gt = np.asarray(size_pred_m, np.float64), np.asarray(size_gt_m, np.float64)
    abs_err_m = np.abs(pred - gt)
    return 100.0 * float(abs_err_m.mean()), float((abs_err_m / gt).mean())


def object_errors(category: str, rotation_pred: np.ndarray, translation_pred_m: np.ndarray, size_pred_m: np.ndarray,
                  rotation_gt: np.ndarray, translation_gt_m: np.ndarray, size_gt_m: np.ndarray, *,
                  symmetric: bool | None = None, handle_visible: bool | None = None, score: float = 1.0,
                  key: str | None = None, sweep_step_deg: float = SWEEP_STEP_DEG) -> ObjectErrors:
    """All errors of one prediction against its ground truth.

    Args:
        category: one of :data:`fsnet.shared.categories.CATEGORIES`.
        rotation_pred, rotation_gt: (3, 3) proper rotations ``R_cam_from_obj``.
        translation_pred_m, translation_gt_m: (3,) box centres in the camera frame, metres.
        size_pred_m, size_gt_m: (3,) box extents in the object frame, metres; ground truth > 0.
        symmetric: override; by default :func:`object_symmetric` of ``category`` and ``handle_visible``.
        handle_visible: for mugs, whether the handle is visible in this frame.
        score: confidence of the prediction (used by the average precision).
        key: an identifier carried through to the per-object records (e.g. ``"scene/frame/instance"``).
        sweep_step_deg: grid step of the symmetric IoU sweep, degrees.
    Raises:
        ValueError: for a rotation that is not proper, a non-finite value, a negative predicted size
            or a ground-truth size that is not positive.
    """
    check_category(category)
    R_pred, R_gt = np.asarray(rotation_pred, np.float64), np.asarray(rotation_gt, np.float64)
    for name, R in (("rotation_pred", R_pred), ("rotation_gt", R_gt)):
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not is_rotation_matrix(R, atol=1e-5):
            raise ValueError(f"{name} must be a proper 3x3 rotation matrix, got {R.tolist()}")
    for name, v in (("translation_pred_m", translation_pred_m), ("translation_gt_m", translation_gt_m),
                    ("size_pred_m", size_pred_m), ("size_gt_m", size_gt_m)):
        arr = np.asarray(v, np.float64)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    if np.any(np.asarray(size_pred_m, np.float64) < 0):
        raise ValueError(f"size_pred_m must be non-negative, got {size_pred_m!r}")
    if np.any(np.asarray(size_gt_m, np.float64) <= 0):
        raise ValueError(f"size_gt_m must be positive, got {size_gt_m!r}")
    sym = object_symmetric(category, handle_visible) if symmetric is None else bool(symmetric)
    if sym:
        iou, _ = symmetric_box_iou_3d(R_pred, translation_pred_m, size_pred_m, R_gt, translation_gt_m, size_gt_m,
                                      step_deg=sweep_step_deg)
    else:
        iou = box_iou_3d(R_pred, translation_pred_m, size_pred_m, R_gt, translation_gt_m, size_gt_m)
    size_err_cm, size_rel_err = size_errors(size_pred_m, size_gt_m)
    return ObjectErrors(
        category=category, symmetric=sym,
        rot_err_deg=float(rotation_error_deg(R_pred, R_gt, sym)),
        trans_err_cm=translation_error_cm(translation_pred_m, translation_gt_m),
        size_err_cm=size_err_cm, size_rel_err=size_rel_err, iou_3d=iou,
        iou_3d_legacy=nocs_legacy_iou(R_pred, translation_pred_m, size_pred_m, R_gt, translation_gt_m, size_gt_m, sym),
        iou_3d_aabb=camera_aabb_iou(R_pred, translation_pred_m, size_pred_m, R_gt, translation_gt_m, size_gt_m, sym),
        score=float(score), key=key)


def missing_errors(category: str, *, symmetric: bool | None = None, handle_visible: bool | None = None,
                   key: str | None = None) -> ObjectErrors:
    """The record of a ground-truth object that got no pose (the estimator failed or skipped it)."""
    check_category(category)
    sym = object_symmetric(category, handle_visible) if symmetric is None else bool(symmetric)
    inf = math.inf
    return ObjectErrors(category=category, symmetric=sym, rot_err_deg=inf, trans_err_cm=inf, size_err_cm=inf,
                        size_rel_err=inf, iou_3d=0.0, iou_3d_legacy=0.0, iou_3d_aabb=0.0, score=0.0,
                        missing=True, key=key)
