"""Category-level pose evaluation: per-object errors, exact 3D IoU, NOCS-style aggregation, reports.

See docs/evaluation.md for every definition. The entry points:

- :class:`PoseEvaluator`: ``add(...)`` / ``add_estimate(pred, gt)`` per object, then ``summary()``.
- :func:`object_errors`: all errors of one prediction.
- :func:`box_iou_3d`, :func:`symmetric_box_iou_3d`, :func:`nocs_legacy_iou`: the IoUs.
"""

from shared.evaluation.accumulator import PoseEvaluator
from shared.evaluation.box_iou import box_intersection_volume_m3, box_iou_3d
from shared.evaluation.errors import (
    ObjectErrors,
    missing_errors,
    object_errors,
    object_symmetric,
    size_errors,
    translation_error_cm,
)
from shared.evaluation.legacy_iou import camera_aabb_iou, nocs_legacy_iou
from shared.evaluation.symmetric_iou import symmetric_box_iou_3d

__all__ = [
    "ObjectErrors", "PoseEvaluator", "box_intersection_volume_m3", "box_iou_3d", "camera_aabb_iou",
    "missing_errors", "nocs_legacy_iou", "object_errors", "object_symmetric", "size_errors",
    "symmetric_box_iou_3d", "translation_error_cm",
]
