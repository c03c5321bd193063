"""Detection quality of the 2D detector: box IoU, NOCS-protocol matching to ground truth, COCO AP.

CONVENTIONS
- Boxes are ``(x1, y1, x2, y2)`` in pixels, x to the right and y down, ``(x1, y1)`` the top-left
  corner, so ``x2 - x1`` is the width (as in geometry/boxes.py). ``x2 >= x1`` and ``y2 >= y1``;
  a box with zero width or height is allowed and overlaps nothing.
- IoU is over float areas, ``w * h`` with no ``+ 1`` (pycocotools computes it the same way);
  a pair with zero union has IoU 0, never NaN.
- Categories are registered names (``fsnet.shared.categories``), one per box.
- Matching is greedy by descending score, ties in index order (earlier detection first); a
  detection matches when its IoU is ``>= iou_threshold``.
- Average precisions are in percent, 0-100.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from fsnet.shared.categories import UnknownCategoryError, category_index, check_category

#: COCO's defaults that :func:`detection_ap` reads its numbers at.
_COCO_AREA_RANGE = "all"
_COCO_MAX_DETS = 100


def box_iou_xyxy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box of ``a`` (N, 4) with every box of ``b`` (M, 4), xyxy: (N, M) float64."""
    a = _boxes("a", a)
    b = _boxes("b", b)
    top_left = np.maximum(a[:, None, :2], b[None, :, :2])
    bottom_right = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(bottom_right - top_left, 0.0, None), axis=-1)
    area_a = np.prod(a[:, 2:] - a[:, :2], axis=-1)
    area_b = np.prod(b[:, 2:] - b[:, :2], axis=-1)
    union = area_a[:, None] + area_b[None, :] - inter
    # Two zero-area boxes have zero union; their IoU is 0 by convention, and np.divide's `where`
    # keeps the 0/0 from being evaluated at all (no RuntimeWarning).
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


@dataclass(frozen=True)
class DetectionMatch:
    """Detections of one image matched to its ground-truth objects (indices into the inputs).

    Attributes:
        pairs: ``(det_index, gt_index)`` of each match, in the greedy order (descending score).
        unmatched_gt: ground-truth objects no detection matched, ascending; they fail every pose threshold.
        false_positives: detections that matched nothing, ascending.
    """

    pairs: tuple[tuple[int, int], ...]
    unmatched_gt: tuple[int, ...]
    false_positives: tuple[int, ...]


def match_detections(gt_boxes_xyxy: np.ndarray, gt_categories: Sequence[str], det_boxes_xyxy: np.ndarray,
                     det_categories: Sequence[str], det_scores: np.ndarray, *,
                     iou_threshold: float = 0.5) -> DetectionMatch:
    """Match one image's detections to its ground-truth objects, as the NOCS pose evaluation does.

    Detections are taken by descending score (ties: lower index first); each takes the still-unmatched
    ground-truth object of its own category with the highest 2D IoU (ties: lower index), if that IoU is
    ``>= iou_threshold``. Each ground-truth object is matched at most once.

    Args:
        gt_boxes_xyxy: (N, 4) ground-truth boxes; N may be 0.
        gt_categories: (N,) their category names.
        det_boxes_xyxy: (M, 4) detected boxes; M may be 0.
        det_categories: (M,) their category names.
        det_scores: (M,) their confidences (any finite values; only their order matters).
        iou_threshold: in (0, 1].

    Raises:
        ValueError: naming the argument whose shape, length or values are wrong.
    """
    image = ImageDetections(gt_boxes_xyxy, gt_categories, det_boxes_xyxy, det_categories, det_scores)
    if not 0.0 < iou_threshold <= 1.0:
        raise ValueError(f"iou_threshold must be in (0, 1], got {iou_threshold!r}")
    iou = box_iou_xyxy(image.det_boxes_xyxy, image.gt_boxes_xyxy)
    gt_cats = np.asarray(image.gt_categories, dtype=object)
    matched = np.zeros(len(gt_cats), dtype=bool)
    pairs: list[tuple[int, int]] = []
    false_positives: list[int] = []
    for d in np.argsort(-image.det_scores, kind="stable"):
        # -1 is below any admissible threshold, so ineligible objects can never be taken.
        candidates = np.where(~matched & (gt_cats == image.det_categories[d]), iou[d], -1.0)
        g = int(np.argmax(candidates)) if candidates.size else -1
        if g >= 0 and candidates[g] >= iou_threshold:
            matched[g] = True
            pairs.append((int(d), g))
        else:
            false_positives.append(int(d))
    return DetectionMatch(pairs=tuple(pairs), unmatched_gt=tuple(int(g) for g in np.flatnonzero(~matched)),
                          false_positives=tuple(sorted(false_positives)))


@dataclass(frozen=True, eq=False)
class ImageDetections:
    """One image's ground truth and detections, for :func:`detection_ap`; validated and read-only.

    Attributes:
        gt_boxes_xyxy: (N, 4) float64 ground-truth boxes; N may be 0.
        gt_categories: (N,) their category names.
        det_boxes_xyxy: (M, 4) float64 detected boxes; M may be 0.
        det_categories: (M,) their category names.
        det_scores: (M,) float64 confidences.

    Raises:
        ValueError: naming the field whose shape, length or values are wrong.
    """

    gt_boxes_xyxy: np.ndarray
    gt_categories: tuple[str, ...]
    det_boxes_xyxy: np.ndarray
    det_categories: tuple[str, ...]
    det_scores: np.ndarray

    def __post_init__(self) -> None:
        gt_boxes = _boxes("gt_boxes_xyxy", self.gt_boxes_xyxy)
        det_boxes = _boxes("det_boxes_xyxy", self.det_boxes_xyxy)
        scores = np.array(self.det_scores, dtype=np.float64)
        if scores.shape != (len(det_boxes),) or not np.all(np.isfinite(scores)):
            raise ValueError(f"det_scores must be {len(det_boxes)} finite scores (one per detection), "
                             f"got shape {scores.shape}")
        # Validated read-only copies, so that a record cannot change after it was checked.
        object.__setattr__(self, "gt_boxes_xyxy", _read_only(gt_boxes))
        object.__setattr__(self, "gt_categories", _categories("gt_categories", self.gt_categories, len(gt_boxes)))
        object.__setattr__(self, "det_boxes_xyxy", _read_only(det_boxes))
        object.__setattr__(self, "det_categories",
                           _categories("det_categories", self.det_categories, len(det_boxes)))
        object.__setattr__(self, "det_scores", _read_only(scores))


@dataclass(frozen=True)
class CategoryAP:
    """COCO box AP of one category (percent) and what it was computed from.

    Attributes:
        ap50: AP at IoU 0.5.
        ap: AP averaged over IoU 0.50:0.05:0.95 (COCO's headline AP).
        num_gt: ground-truth objects of the category over all images.
        num_detections: detections of the category over all images (before COCO's cut at 100).
    """

    ap50: float
    ap: float
    num_gt: int
    num_detections: int


@dataclass(frozen=True)
class DetectionAP:
    """Per-category COCO AP over a set of images, and its means (percent).

    Attributes:
        per_category: one entry per category with at least one ground-truth object, in registry order.
        mean_ap50: mean of ``ap50`` over ``per_category`` (NaN when it is empty).
        mean_ap: mean of ``ap`` over ``per_category`` (NaN when it is empty).
        detections_without_gt: categories that were detected but have no ground-truth object anywhere,
            with their numbers of detections; COCO gives them AP -1 (undefined), so they are in no mean.
    """

    per_category: dict[str, CategoryAP]
    mean_ap50: float
    mean_ap: float
    detections_without_gt: dict[str, int]


def detection_ap(images: Sequence[ImageDetections]) -> DetectionAP:
    """Per-category COCO box AP (``pycocotools``, iouType "bbox") of detections against ground truth.

    Read at COCO's default area range "all" and maxDets 100: COCO keeps at most the 100
    highest-scoring detections of each category in each image (ties: earlier first) and drops the
    rest, so an image with more than 100 detections of a category is cut at 100. A category with
    ground truth but no detection has AP 0 and counts in the means; a category with detections
    but no ground truth is left out of them (see :class:`DetectionAP`).

    Args:
        images: the per-image records; at least one.

    Raises:
        ValueError: for an empty ``images``.
    """
    if len(images) == 0:
        raise ValueError("images must hold at least one ImageDetections record")
    num_gt: dict[str, int] = {}
    num_det: dict[str, int] = {}
    for image in images:
        for name in image.gt_categories:
            num_gt[name] = num_gt.get(name, 0) + 1
        for name in image.det_categories:
            num_det[name] = num_det.get(name, 0) + 1
    names = sorted(set(num_gt) | set(num_det), key=category_index)
    with_gt = [name for name in names if name in num_gt]
    # Zero detections: loadRes fails on an empty list, and the answer is known without it.
    ap50, ap = _coco_ap(images, names) if num_det else ({}, {})
    per_category = {name: CategoryAP(ap50=ap50.get(name, 0.0), ap=ap.get(name, 0.0), num_gt=num_gt[name],
                                     num_detections=num_det.get(name, 0)) for name in with_gt}
    means = [(c.ap50, c.ap) for c in per_category.values()]
    mean_ap50, mean_ap = np.mean(means, axis=0) if means else (np.nan, np.nan)
    return DetectionAP(per_category=per_category, mean_ap50=float(mean_ap50), mean_ap=float(mean_ap),
                       detections_without_gt={name: num_det[name] for name in names if name not in num_gt})


def _coco_ap(images: Sequence[ImageDetections], names: list[str]) -> tuple[dict[str, float], dict[str, float]]:
    """AP50 and AP (percent) per category that COCO scores (has ground truth); needs >= 1 detection."""
    gt_anns: list[dict] = []
    det_anns: list[dict] = []
    for image_id, image in enumerate(images, start=1):
        for box, name in zip(image.gt_boxes_xyxy, image.gt_categories, strict=True):
            x, y, w, h = _xywh(box)
            # COCOeval reads `area` for the area ranges and `iscrowd` for its ignore flags; ids start at 1
            # because a match is stored as the matched id and 0 means unmatched.
            gt_anns.append({"id": len(gt_anns) + 1, "image_id": image_id, "category_id": _coco_id(name),
                            "bbox": [x, y, w, h], "area": w * h, "iscrowd": 0})
        for box, name, score in zip(image.det_boxes_xyxy, image.det_categories, image.det_scores, strict=True):
            det_anns.append({"image_id": image_id, "category_id": _coco_id(name), "bbox": list(_xywh(box)),
                             "score": float(score)})
    # pycocotools prints progress to stdout in createIndex, loadRes, evaluate and accumulate.
    # redirect_stdout swaps sys.stdout process-wide, so another thread's prints go quiet meanwhile.
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = COCO()
        coco_gt.dataset = {"images": [{"id": i} for i in range(1, len(images) + 1)], "annotations": gt_anns,
                           "categories": [{"id": _coco_id(name), "name": name} for name in names]}
        coco_gt.createIndex()
        evaluator = COCOeval(coco_gt, coco_gt.loadRes(det_anns), iouType="bbox")
        evaluator.evaluate()
        evaluator.accumulate()
    params = evaluator.params
    # [T, R, K, A, M] -> [T, R, K] at area "all", maxDets 100; K follows params.catIds (sorted ids).
    precision = evaluator.eval["precision"][:, :, :, params.areaRngLbl.index(_COCO_AREA_RANGE),
                                            params.maxDets.index(_COCO_MAX_DETS)]
    name_of = {_coco_id(name): name for name in names}
    ap50: dict[str, float] = {}
    ap: dict[str, float] = {}
    for k, cat_id in enumerate(params.catIds):
        p = precision[:, :, k]
        # -1 throughout marks a category without ground truth: COCO leaves its AP undefined.
        if not np.any(p > -1):
            continue
        per_iou = np.array([row[row > -1].mean() for row in p])
        ap50[name_of[cat_id]] = 100.0 * float(per_iou[0])
        ap[name_of[cat_id]] = 100.0 * float(per_iou.mean())
    return ap50, ap


def _coco_id(name: str) -> int:
    """COCO category id of a registered category: its index + 1 (COCO ids are conventionally >= 1)."""
    return category_index(name) + 1


def _xywh(box: np.ndarray) -> tuple[float, float, float, float]:
    """COCO's (x, y, w, h) of an xyxy box, as Python floats (COCO's JSON-like records)."""
    x1, y1, x2, y2 = (float(v) for v in box)
    return x1, y1, x2 - x1, y2 - y1


def _boxes(arg: str, value: np.ndarray) -> np.ndarray:
    """``value`` as a validated (K, 4) float64 copy of xyxy boxes; an empty input is (0, 4)."""
    boxes = np.array(value, dtype=np.float64)
    if boxes.size == 0:
        return boxes.reshape(0, 4)
    if boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f"{arg} must have shape (K, 4) (xyxy boxes), got {boxes.shape}")
    if not np.all(np.isfinite(boxes)):
        raise ValueError(f"{arg} holds non-finite coordinates")
    inverted = np.flatnonzero(np.any(boxes[:, 2:] < boxes[:, :2], axis=1))
    if inverted.size:
        raise ValueError(f"{arg}[{inverted[0]}] = {boxes[inverted[0]].tolist()} has x2 < x1 or y2 < y1")
    return boxes


def _categories(arg: str, value: Sequence[str], count: int) -> tuple[str, ...]:
    """``value`` as a tuple of ``count`` registered category names."""
    array = np.asarray(value, dtype=object)
    if array.ndim != 1 and array.size > 0:
        raise ValueError(f"{arg} must be a flat sequence of category names, got shape {array.shape}")
    names = tuple(str(v) for v in array.reshape(-1))
    if len(names) != count:
        raise ValueError(f"{arg} must have one category per box ({count}), got {len(names)}")
    try:
        return tuple(check_category(name) for name in names)
    except UnknownCategoryError as error:
        raise ValueError(f"{arg}: {error}") from error


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array
