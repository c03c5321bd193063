"""Accumulate per-object errors over a data set and summarise them per category and as a mean over categories.

CONVENTIONS
- One record per ground-truth object, in the order they were added; see shared/evaluation/errors.py
  for the per-object definitions and shared/evaluation/curves.py for the pass rules.
- Accuracies and APs are fractions in [0, 1]; errors in degrees and centimetres.
- "mean" is the unweighted mean over the categories that have at least one object (as the NOCS
  code and every published table average over classes), counts are summed.
- :meth:`PoseEvaluator.summary` is deterministic: it depends only on the records, not on timing or
  randomness, and equal scores are ranked as blocks (curves.py).
"""

from __future__ import annotations

import math

import numpy as np

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.evaluation.curves import accuracy, average_precision_curve, passes_above, passes_below
from fsnet.shared.evaluation.errors import ObjectErrors, missing_errors, object_errors
from fsnet.shared.evaluation.symmetric_iou import SWEEP_STEP_DEG
from fsnet.shared.messages.frame import ObjectAnnotation
from fsnet.shared.messages.pose import ObjectPose

#: Version of the layout of :meth:`PoseEvaluator.summary` (and of metrics.json).
SUMMARY_SCHEMA = "fsnet-eval/1"
#: Curve thresholds: IoU 0..1 in steps of 0.01, rotation 0..60 degrees in 1, translation 0..15 cm in 0.5.
IOU_THRESHOLDS = np.round(np.linspace(0.0, 1.0, 101), 2)
ROT_THRESHOLDS_DEG = np.arange(0.0, 61.0, 1.0)
TRANS_THRESHOLDS_CM = np.arange(0.0, 15.25, 0.5)
#: The table's operating points.
IOU_POINTS: dict[str, float] = {"iou25": 0.25, "iou50": 0.50, "iou75": 0.75}
POSE_POINTS: dict[str, tuple[float, float]] = {
    "5deg2cm": (5.0, 2.0), "5deg5cm": (5.0, 5.0), "10deg2cm": (10.0, 2.0), "10deg5cm": (10.0, 5.0),
    "10deg10cm": (10.0, 10.0),
}


def _fmean(values: list[float]) -> float:
    """Mean with an exactly rounded sum, so that it does not depend on the order of the values."""
    return math.fsum(values) / len(values)


def _json_float(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _json_list(values: np.ndarray) -> list[float | None]:
    return [_json_float(v) for v in np.asarray(values, np.float64)]


def _category_block(records: list[ObjectErrors]) -> dict:
    """The summary of one category's records (at least one)."""
    scores = np.array([r.score for r in records])
    predicted = np.array([not r.missing for r in records])
    rot = np.array([r.rot_err_deg for r in records])
    trans = np.array([r.trans_err_cm for r in records])
    ious = {name: np.array([getattr(r, name) for r in records]) for name in ("iou_3d", "iou_3d_legacy", "iou_3d_aabb")}

    def points(iou: np.ndarray) -> tuple[dict, dict]:
        acc, ap = {}, {}
        for name, tau in IOU_POINTS.items():
            passes = passes_above(iou, np.array([tau]))
            acc[name] = float(accuracy(passes)[0])
            ap[name] = float(average_precision_curve(scores, passes, predicted)[0])
        return acc, ap

    acc, ap = points(ious["iou_3d"])
    for name, (deg, cm) in POSE_POINTS.items():
        passes = passes_below(rot, np.array([deg])) & passes_below(trans, np.array([cm]))
        acc[name] = float(accuracy(passes)[0])
        ap[name] = float(average_precision_curve(scores, passes, predicted)[0])
    acc_legacy, ap_legacy = points(ious["iou_3d_legacy"])
    acc_aabb, _ = points(ious["iou_3d_aabb"])

    curve_passes = {"iou": passes_above(ious["iou_3d"], IOU_THRESHOLDS),
                    "rot_deg": passes_below(rot, ROT_THRESHOLDS_DEG),
                    "trans_cm": passes_below(trans, TRANS_THRESHOLDS_CM)}
    curves = {name: {"accuracy": _json_list(accuracy(p)),
                     "ap": _json_list(average_precision_curve(scores, p, predicted))}
              for name, p in curve_passes.items()}

    done = [r for r in records if not r.missing]

    def stat(fn, name: str) -> float | None:
        return _json_float(float(fn([getattr(r, name) for r in done]))) if done else None

    errors = {
        "rot_err_deg_mean": stat(_fmean, "rot_err_deg"), "rot_err_deg_median": stat(np.median, "rot_err_deg"),
        "trans_err_cm_mean": stat(_fmean, "trans_err_cm"), "trans_err_cm_median": stat(np.median, "trans_err_cm"),
        "size_err_cm_mean": stat(_fmean, "size_err_cm"), "size_rel_err_mean": stat(_fmean, "size_rel_err"),
        "iou_3d_mean": stat(_fmean, "iou_3d"), "iou_3d_legacy_mean": stat(_fmean, "iou_3d_legacy"),
    }
    return {
        "n_objects": len(records), "n_missing": int(np.sum(~predicted)),
        "n_symmetric": sum(r.symmetric for r in records),
        "accuracy": acc, "accuracy_legacy_iou": acc_legacy, "accuracy_aabb_iou": acc_aabb,
        "ap": ap, "ap_legacy_iou": ap_legacy, "errors": errors, "curves": curves,
    }


def mean_of_leaves(values: list) -> object:
    """Mean over categories of matching leaves of the category blocks: dicts by key, lists elementwise."""
    first = values[0]
    if isinstance(first, dict):
        return {k: mean_of_leaves([v[k] for v in values]) for k in first}
    if isinstance(first, list):
        return [mean_of_leaves([v[i] for v in values]) for i in range(len(first))]
    present = [v for v in values if v is not None]
    return _fmean(present) if present else None


def _mean_block(blocks: list[dict]) -> dict:
    counts = {k: sum(b[k] for b in blocks) for k in ("n_objects", "n_missing", "n_symmetric")}
    rest = {k: mean_of_leaves([b[k] for b in blocks]) for k in blocks[0] if k not in counts}
    return {**counts, "n_categories": len(blocks), **rest}


class PoseEvaluator:
    """Collects one :class:`ObjectErrors` per ground-truth object and summarises them.

    Example::

        ev = PoseEvaluator()
        ev.add("can", R_pred, t_pred_m, s_pred_m, R_gt, t_gt_m, s_gt_m)
        ev.add_estimate(object_pose, annotation, key="scene0/frame3")
        metrics = ev.summary()
    """

    def __init__(self, sweep_step_deg: float = SWEEP_STEP_DEG) -> None:
        self.sweep_step_deg = sweep_step_deg
        self.records: list[ObjectErrors] = []

    def add(self, category: str, rotation_pred: np.ndarray, translation_pred_m: np.ndarray,
            size_pred_m: np.ndarray, rotation_gt: np.ndarray, translation_gt_m: np.ndarray,
            size_gt_m: np.ndarray, *, symmetric: bool | None = None, handle_visible: bool | None = None,
            score: float = 1.0, key: str | None = None) -> ObjectErrors:
        """Add one prediction and its ground truth (arguments as :func:`~.errors.object_errors`)."""
        record = object_errors(category, rotation_pred, translation_pred_m, size_pred_m, rotation_gt,
                               translation_gt_m, size_gt_m, symmetric=symmetric, handle_visible=handle_visible,
                               score=score, key=key, sweep_step_deg=self.sweep_step_deg)
        self.records.append(record)
        return record

    def add_missing(self, category: str, *, symmetric: bool | None = None, handle_visible: bool | None = None,
                    key: str | None = None) -> ObjectErrors:
        """Add a ground-truth object that got no pose: it fails every threshold and counts in every recall."""
        record = missing_errors(category, symmetric=symmetric, handle_visible=handle_visible, key=key)
        self.records.append(record)
        return record

    def add_estimate(self, pred: ObjectPose | None, gt: ObjectAnnotation, key: str | None = None) -> ObjectErrors:
        """Add a message-level pair: ``pred`` None or carrying ``error`` counts as missing.

        Raises:
            ValueError: when the prediction's category is not the ground truth's (a pairing mistake).
        """
        if pred is not None and pred.category != gt.category:
            raise ValueError(f"prediction for a {pred.category} paired with a ground-truth {gt.category}")
        if pred is None or pred.error is not None or pred.rotation is None:
            return self.add_missing(gt.category, symmetric=gt.symmetric_about_y(), key=key)
        return self.add(gt.category, np.asarray(pred.rotation), np.asarray(pred.translation_m),
                        np.asarray(pred.size_m), gt.rotation_matrix(), np.asarray(gt.translation_m),
                        np.asarray(gt.size_m), symmetric=gt.symmetric_about_y(), score=pred.score, key=key)

    def summary(self, include_objects: bool = True) -> dict:
        """Per-category and mean metrics as a JSON-able dict (layout in docs/evaluation.md).

        Args:
            include_objects: also list every per-object record under ``"objects"``.
        """
        by_category = {c: [r for r in self.records if r.category == c] for c in CATEGORIES}
        blocks = {c: _category_block(recs) for c, recs in by_category.items() if recs}
        out = {
            "schema": SUMMARY_SCHEMA,
            "n_objects": len(self.records),
            "categories": list(blocks),
            "thresholds": {"iou": IOU_THRESHOLDS.tolist(), "rot_deg": ROT_THRESHOLDS_DEG.tolist(),
                           "trans_cm": TRANS_THRESHOLDS_CM.tolist()},
            "operating_points": {"iou": IOU_POINTS, "pose_deg_cm": {k: list(v) for k, v in POSE_POINTS.items()}},
            "pass_rules": {"iou": "iou > threshold", "pose": "rot_err_deg <= deg and trans_err_cm <= cm"},
            "symmetric_sweep_step_deg": self.sweep_step_deg,
            "per_category": blocks,
            "mean": _mean_block(list(blocks.values())) if blocks else None,
        }
        if include_objects:
            out["objects"] = [r.to_json() for r in self.records]
        return out
