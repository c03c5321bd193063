"""The NOCS evaluation protocol (``compute_mAP``), so that a number here can be set beside a published table.

CONVENTIONS
- Poses as in shared/evaluation/errors.py: ``R_cam_from_obj`` (3, 3) proper rotations, ``t`` (3,) box
  centres and ``s`` (3,) extents in metres; errors in degrees and centimetres.
- Predictions and ground truth are compared only within a category (the protocol's per-class loop).
- APs are fractions in [0, 1]; "mean" is the unweighted mean over the categories with at least one
  ground-truth object (the published code divides by the six classes, all present in REAL275).

What the protocol does, as the public code does it (mentian/object-deformnet ``lib/utils.py`` ``compute_mAP``,
which SPD, SGPA, GPV-Pose, HS-Pose and most category-level repositories call; NOCS
``utils.compute_degree_cm_mAP`` before it). Per image and category:

1. **3D IoU matching**, at every IoU threshold ``tau``: the predictions, by descending score, each take
   the still-unmatched ground-truth object with the highest 3D IoU, if that IoU is ``> tau``.
2. **Pose matching**, at every (degrees, centimetres) pair: each prediction, in score order, takes the
   still-unmatched ground-truth object whose ``rot_err_deg + trans_err_cm`` is smallest among those
   with ``rot_err_deg <= deg`` and ``trans_err_cm <= cm``.
3. **AP**, per category and threshold: every prediction of the category over the data set, by
   descending score; true positives are the matched ones; precision over the predictions so far,
   recall over the ground-truth objects; the VOC all-point area under the monotone precision envelope.

Step 2 takes part in two modes. **comparable** (the published ``use_matches_for_pose=True``): only the
predictions and ground-truth objects that step 1 matched at IoU 0.1 take part, so a missed object
drops out of the pose recall and a prediction far from every object out of the pose precision.
**strict** (``use_matches_for_pose=False``): every prediction and every ground-truth object takes part.
Step 1 is run with both the legacy IoU (shared/evaluation/legacy_iou.py, what published tables used)
and the exact one; the comparable pose APs therefore exist for each, the strict ones once.

Orders follow the public code call for call (``np.argsort(scores)[::-1]`` for predictions, the same for
IoUs, ``np.argsort(deg + cm)`` for pose candidates), so ties are broken the same way given the same
inputs. One deliberate difference: a detection that got no pose (too few depth points) is a
prediction that matches nothing; the public code gives such objects an identity pose and zero size,
which can match by accident.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fsnet.shared.categories import CATEGORIES, check_category
from fsnet.shared.evaluation.accumulator import mean_of_leaves
from fsnet.shared.evaluation.box_iou import box_iou_3d
from fsnet.shared.evaluation.errors import translation_error_cm
from fsnet.shared.evaluation.legacy_iou import nocs_legacy_iou
from fsnet.shared.evaluation.symmetric_iou import symmetric_box_iou_3d
from fsnet.shared.geometry.rotations import rotation_error_deg

#: Version of the layout of :meth:`NocsProtocol.summary`.
PROTOCOL_SCHEMA = "fsnet-nocs-protocol/1"
#: The published evaluation's thresholds: IoU 0..1 in 0.01, 0..60 degrees in 1 and 0..10 cm in 0.5, plus the
#: unconstrained 360 degrees and 100 cm that the code appends.
IOU_THRESHOLDS = np.array([i / 100 for i in range(101)])
DEG_THRESHOLDS = np.array([*range(61), 360], dtype=np.float64)
CM_THRESHOLDS = np.array([*(i / 2 for i in range(21)), 100.0])
#: The IoU at which step 1's matches gate the comparable pose matching (``iou_pose_thres``).
POSE_IOU_THRESHOLD = 0.1
IOU_KINDS = ("legacy", "exact")
POSE_SHAPE = (len(DEG_THRESHOLDS), len(CM_THRESHOLDS))
#: The table's operating points: IoU thresholds and (degrees, centimetres) pairs.
IOU_POINTS: dict[str, float] = {"iou25": 0.25, "iou50": 0.50, "iou75": 0.75}
POSE_POINTS: dict[str, tuple[float, float]] = {
    "5deg2cm": (5.0, 2.0), "5deg5cm": (5.0, 5.0), "10deg2cm": (10.0, 2.0), "10deg5cm": (10.0, 5.0),
    "10deg10cm": (10.0, 10.0),
}


@dataclass(frozen=True, eq=False)
class GroundTruthObject:
    """A ground-truth object of one image.

    Attributes:
        category: its category.
        rotation: (3, 3) ``R_cam_from_obj``.
        translation_m: (3,) box centre, camera frame.
        size_m: (3,) extents along the object axes.
        symmetric: evaluated as symmetric about its Y axis (``ObjectAnnotation.symmetric_about_y``).
    """

    category: str
    rotation: np.ndarray
    translation_m: np.ndarray
    size_m: np.ndarray
    symmetric: bool


@dataclass(frozen=True, eq=False)
class PredictedObject:
    """A prediction of one image: a detection and the pose estimated for it (None where none was).

    Attributes:
        category: the detection's category.
        score: the detection's confidence.
        rotation, translation_m, size_m: the pose as in :class:`GroundTruthObject`, or all None.
    """

    category: str
    score: float
    rotation: np.ndarray | None = None
    translation_m: np.ndarray | None = None
    size_m: np.ndarray | None = None

    @property
    def posed(self) -> bool:
        return self.rotation is not None


def iou_matches(ious: np.ndarray, thresholds: np.ndarray = IOU_THRESHOLDS) -> tuple[np.ndarray, np.ndarray]:
    """Step 1 on one image and category: which predictions and ground-truth objects match at each threshold.

    Args:
        ious: (P, G) IoU of each prediction (in descending score order) with each ground-truth object;
            a negative value never matches.
        thresholds: (T,) IoU thresholds; a match needs ``iou > threshold``.
    Returns:
        ``(pred_matched, gt_matched)``: (T, P) and (T, G) bool.
    """
    n_pred, n_gt = ious.shape
    pred_matched = np.zeros((len(thresholds), n_pred), dtype=bool)
    gt_matched = np.zeros((len(thresholds), n_gt), dtype=bool)
    if n_gt == 0:
        return pred_matched, gt_matched
    rows = np.arange(len(thresholds))
    for i in range(n_pred):
        order = np.argsort(ious[i])[::-1]
        # (T, G) in candidate order: free and above the threshold; the first such is the match.
        candidates = ~gt_matched[:, order] & (ious[i, order][None, :] > thresholds[:, None])
        found = candidates.any(axis=1)
        first = order[np.argmax(candidates, axis=1)]
        pred_matched[found, i] = True
        gt_matched[rows[found], first[found]] = True
    return pred_matched, gt_matched


def pose_matches(rot_err_deg: np.ndarray, trans_err_cm: np.ndarray, deg_thresholds: np.ndarray = DEG_THRESHOLDS,
                 cm_thresholds: np.ndarray = CM_THRESHOLDS) -> np.ndarray:
    """Step 2 on one image and category: which predictions match at each (degrees, centimetres) pair.

    Args:
        rot_err_deg, trans_err_cm: (P, G) errors of each prediction (in descending score order) against
            each ground-truth object; infinite for a prediction without a pose.
        deg_thresholds: (D,); cm_thresholds: (C,). A match needs ``rot <= deg`` and ``trans <= cm``.
    Returns:
        (D, C, P) bool.
    """
    n_pred, n_gt = rot_err_deg.shape
    shape = (len(deg_thresholds), len(cm_thresholds))
    pred_matched = np.zeros((*shape, n_pred), dtype=bool)
    if n_gt == 0:
        return pred_matched
    gt_matched = np.zeros((*shape, n_gt), dtype=bool)
    d_index, c_index = np.indices(shape)
    for i in range(n_pred):
        order = np.argsort(rot_err_deg[i] + trans_err_cm[i])
        rot, trans = rot_err_deg[i, order], trans_err_cm[i, order]
        candidates = (~gt_matched[..., order] & (rot <= deg_thresholds[:, None, None])
                      & (trans <= cm_thresholds[None, :, None]))
        found = candidates.any(axis=-1)
        first = order[np.argmax(candidates, axis=-1)]
        pred_matched[found, i] = True
        gt_matched[d_index[found], c_index[found], first[found]] = True
    return pred_matched


def average_precision(matched: np.ndarray, scores: np.ndarray, n_gt: int) -> np.ndarray:
    """Step 3: VOC all-point AP of predictions over a data set, for every threshold at once.

    Args:
        matched: (..., N) bool, whether each prediction is a true positive at each threshold.
        scores: (N,) their scores.
        n_gt: the number of ground-truth objects (> 0).
    Returns:
        (...) AP in [0, 1].
    """
    if n_gt <= 0:
        raise ValueError(f"average precision needs ground truth, got n_gt={n_gt}")
    order = np.argsort(scores)[::-1]
    tp = np.cumsum(matched[..., order], axis=-1)
    ranks = np.arange(1, len(order) + 1)
    precision = np.concatenate([np.zeros((*matched.shape[:-1], 1)), tp / ranks, np.zeros((*matched.shape[:-1], 1))],
                               axis=-1)
    recall = np.concatenate([np.zeros((*matched.shape[:-1], 1)), tp / n_gt, np.ones((*matched.shape[:-1], 1))],
                            axis=-1)
    envelope = np.flip(np.maximum.accumulate(np.flip(precision, axis=-1), axis=-1), axis=-1)
    # Summing envelope x recall step over every step is the same as over the steps where recall changes.
    return np.sum((recall[..., 1:] - recall[..., :-1]) * envelope[..., 1:], axis=-1)


def _pair_errors(preds: Sequence[PredictedObject], gts: Sequence[GroundTruthObject]) -> dict[str, np.ndarray]:
    """(P, G) legacy and exact IoU (-1 without a pose) and rotation / translation errors (inf without a pose)."""
    out = {name: np.full((len(preds), len(gts)), -1.0) for name in IOU_KINDS}
    out["rot_deg"] = np.full((len(preds), len(gts)), math.inf)
    out["trans_cm"] = np.full((len(preds), len(gts)), math.inf)
    for i, p in enumerate(preds):
        if not p.posed:
            continue
        for j, g in enumerate(gts):
            pose = (p.rotation, p.translation_m, p.size_m, g.rotation, g.translation_m, g.size_m)
            out["legacy"][i, j] = nocs_legacy_iou(*pose, symmetric=g.symmetric)
            out["exact"][i, j] = symmetric_box_iou_3d(*pose)[0] if g.symmetric else box_iou_3d(*pose)
            out["rot_deg"][i, j] = rotation_error_deg(p.rotation, g.rotation, g.symmetric)
            out["trans_cm"][i, j] = translation_error_cm(p.translation_m, g.translation_m)
    return out


def _packed(matched: np.ndarray) -> np.ndarray:
    """(..., P) bool -> (P, ceil(T / 8)) uint8, T the product of the threshold axes: 1 bit per match kept."""
    return np.packbits(matched.reshape(int(np.prod(matched.shape[:-1])), matched.shape[-1]).T, axis=1)


def _unpacked(rows: list[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
    """The inverse of :func:`_packed` over several images: (*shape, sum of their P) bool."""
    bits = np.unpackbits(np.concatenate(rows, axis=0), axis=1, count=int(np.prod(shape))).astype(bool)
    return bits.T.reshape(*shape, len(bits))


@dataclass
class _Category:
    """What the data set's images gave one category: per-prediction matches (bit-packed: a few hundred bytes per
    prediction, so the record stays small on a REAL275-sized set), scores and ground-truth counts."""

    n_gt: int = 0
    scores: list[np.ndarray] = field(default_factory=list)
    iou: dict[str, list[np.ndarray]] = field(default_factory=lambda: {k: [] for k in IOU_KINDS})
    pose: dict[str, list[np.ndarray]] = field(default_factory=dict)
    pose_scores: dict[str, list[np.ndarray]] = field(default_factory=dict)
    pose_n_gt: dict[str, int] = field(default_factory=dict)

    def add_pose(self, variant: str, matched: np.ndarray, scores: np.ndarray, n_gt: int) -> None:
        self.pose.setdefault(variant, []).append(_packed(matched))
        self.pose_scores.setdefault(variant, []).append(scores)
        self.pose_n_gt[variant] = self.pose_n_gt.get(variant, 0) + n_gt


#: The pose-AP variants: the comparable mode with each IoU's matches, and the strict mode.
POSE_VARIANTS = ("comparable_legacy", "comparable_exact", "strict")


class NocsProtocol:
    """Accumulates images, then gives the protocol's APs (module docstring).

    Example::

        protocol = NocsProtocol()
        protocol.add_image(ground_truth_objects, predicted_objects)
        summary = protocol.summary()
    """

    def __init__(self) -> None:
        self._categories: dict[str, _Category] = {}
        self.n_images = 0

    def add_image(self, gts: Sequence[GroundTruthObject], preds: Sequence[PredictedObject]) -> None:
        """Add one image's ground-truth objects and predictions (any order)."""
        for obj in (*gts, *preds):
            check_category(obj.category)
        self.n_images += 1
        for category in {o.category for o in (*gts, *preds)}:
            cat_gts = [g for g in gts if g.category == category]
            cat_preds = [p for p in preds if p.category == category]
            scores = np.array([p.score for p in cat_preds], dtype=np.float64)
            order = np.argsort(scores)[::-1] if len(scores) else np.zeros(0, dtype=np.int64)
            cat_preds = [cat_preds[k] for k in order]
            self._add(self._categories.setdefault(category, _Category()), cat_gts, cat_preds, scores[order])

    def _add(self, record: _Category, gts: list[GroundTruthObject], preds: list[PredictedObject],
             scores: np.ndarray) -> None:
        errors = _pair_errors(preds, gts)
        record.n_gt += len(gts)
        record.scores.append(scores)
        gate = int(np.flatnonzero(np.isclose(IOU_THRESHOLDS, POSE_IOU_THRESHOLD))[0])
        for kind in IOU_KINDS:
            pred_matched, gt_matched = iou_matches(errors[kind])
            record.iou[kind].append(_packed(pred_matched))
            keep_p, keep_g = pred_matched[gate], gt_matched[gate]
            kept = np.ix_(keep_p, keep_g)
            matched = pose_matches(errors["rot_deg"][kept], errors["trans_cm"][kept])
            record.add_pose(f"comparable_{kind}", matched, scores[keep_p], int(keep_g.sum()))
        record.add_pose("strict", pose_matches(errors["rot_deg"], errors["trans_cm"]), scores, len(gts))

    def summary(self) -> dict:
        """The APs per category and their mean, as a JSON-able dict (layout in docs/evaluation.md)."""
        per_category = {}
        for category in CATEGORIES:
            record = self._categories.get(category)
            if record is None or record.n_gt == 0:
                continue
            scores = np.concatenate(record.scores)
            iou_ap = {kind: average_precision(_unpacked(record.iou[kind], IOU_THRESHOLDS.shape), scores, record.n_gt)
                      for kind in IOU_KINDS}
            pose_ap = {}
            for variant in POSE_VARIANTS:
                n_gt = record.pose_n_gt[variant]
                pose_ap[variant] = (average_precision(_unpacked(record.pose[variant], POSE_SHAPE),
                                                      np.concatenate(record.pose_scores[variant]), n_gt)
                                    if n_gt else np.zeros(POSE_SHAPE))
            per_category[category] = _block(iou_ap, pose_ap, record, int(sum(len(s) for s in record.scores)))
        return {
            "schema": PROTOCOL_SCHEMA,
            "n_images": self.n_images,
            "thresholds": {"iou": IOU_THRESHOLDS.tolist(), "deg": DEG_THRESHOLDS.tolist(),
                           "cm": CM_THRESHOLDS.tolist()},
            "pose_iou_threshold": POSE_IOU_THRESHOLD,
            "categories": list(per_category),
            "per_category": per_category,
            "mean": _mean(list(per_category.values())) if per_category else None,
            "detections_without_ground_truth": {c: int(sum(len(s) for s in r.scores)) for c, r in
                                                self._categories.items() if r.n_gt == 0},
        }


def _index(values: np.ndarray, value: float) -> int:
    return int(np.flatnonzero(np.isclose(values, value))[0])


def _block(iou_ap: dict[str, np.ndarray], pose_ap: dict[str, np.ndarray], record: _Category, n_pred: int) -> dict:
    """One category's operating points and curves (fractions)."""
    unconstrained_deg, unconstrained_cm = len(DEG_THRESHOLDS) - 1, len(CM_THRESHOLDS) - 1
    points = {}
    for variant in POSE_VARIANTS:
        kind = "exact" if variant == "strict" else variant.removeprefix("comparable_")
        row = {name: float(iou_ap[kind][_index(IOU_THRESHOLDS, tau)]) for name, tau in IOU_POINTS.items()}
        row.update({name: float(pose_ap[variant][_index(DEG_THRESHOLDS, deg), _index(CM_THRESHOLDS, cm)])
                    for name, (deg, cm) in POSE_POINTS.items()})
        points[variant] = row
    return {
        "n_ground_truth": record.n_gt,
        "n_predictions": n_pred,
        "pose_n_ground_truth": dict(record.pose_n_gt),
        "ap": points,
        "curves": {
            "iou": {kind: iou_ap[kind].tolist() for kind in IOU_KINDS},
            "deg": {v: pose_ap[v][:, unconstrained_cm].tolist() for v in POSE_VARIANTS},
            "cm": {v: pose_ap[v][unconstrained_deg, :].tolist() for v in POSE_VARIANTS},
        },
    }


def _mean(blocks: list[dict]) -> dict:
    """Unweighted mean over categories of every AP leaf; counts summed."""
    return {"n_ground_truth": sum(b["n_ground_truth"] for b in blocks),
            "n_predictions": sum(b["n_predictions"] for b in blocks),
            "pose_n_ground_truth": {v: sum(b["pose_n_ground_truth"][v] for b in blocks) for v in POSE_VARIANTS},
            "n_categories": len(blocks),
            "ap": mean_of_leaves([b["ap"] for b in blocks]), "curves": mean_of_leaves([b["curves"] for b in blocks])}


__all__ = [
    "CM_THRESHOLDS", "DEG_THRESHOLDS", "GroundTruthObject", "IOU_THRESHOLDS", "NocsProtocol", "POSE_IOU_THRESHOLD",
    "POSE_VARIANTS", "PredictedObject", "average_precision", "iou_matches", "pose_matches",
]
