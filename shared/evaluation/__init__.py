"""Category-level pose evaluation: per-object errors, exact 3D IoU, NOCS-style aggregation, reports.

See docs/evaluation.md for every definition. The entry points:

- :func:`evaluate_frames`: (frame, estimate) pairs in, metrics and report files out (``fsnet eval``).
- :class:`PoseEvaluator`: ``add(...)`` / ``add_estimate(pred, gt)`` per object, then ``summary()``.
- :func:`write_report`: metrics.json, metrics.md, curve PNGs and overlays of a summary.
- :func:`object_errors`: all errors of one prediction.
- :func:`box_iou_3d`, :func:`symmetric_box_iou_3d`, :func:`nocs_legacy_iou`: the IoUs.
"""

from fsnet.shared.evaluation.accumulator import PoseEvaluator
from fsnet.shared.evaluation.box_iou import box_intersection_volume_m3, box_iou_3d
from fsnet.shared.evaluation.errors import (
    ObjectErrors,
    missing_errors,
    object_errors,
    object_symmetric,
    size_errors,
    translation_error_cm,
)
from fsnet.shared.evaluation.evaluate import add_frame, evaluate_frames
from fsnet.shared.evaluation.legacy_iou import camera_aabb_iou, nocs_legacy_iou
from fsnet.shared.evaluation.overlay import Overlay, OverlayObject, draw_overlay, overlay_from_frame
from fsnet.shared.evaluation.report import write_report
from fsnet.shared.evaluation.symmetric_iou import symmetric_box_iou_3d

__all__ = [
    "ObjectErrors", "Overlay", "OverlayObject", "PoseEvaluator", "add_frame", "box_intersection_volume_m3",
    "box_iou_3d", "camera_aabb_iou", "draw_overlay", "evaluate_frames", "missing_errors", "nocs_legacy_iou",
    "object_errors", "object_symmetric", "overlay_from_frame", "size_errors", "symmetric_box_iou_3d",
    "translation_error_cm", "write_report",
]
