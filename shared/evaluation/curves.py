"""Accuracy and NOCS-style average precision at a list of thresholds.

CONVENTIONS
- Inputs are per ground-truth object, shape (N,): one prediction (or none) per ground-truth object,
  paired beforehand (with ground-truth or jittered 2D boxes every object has its own detection).
- Pass rules follow the NOCS evaluation code: an IoU passes threshold ``tau`` when ``iou > tau``;
  an error passes threshold ``thr`` when ``err <= thr`` (degrees, centimetres).
- Accuracy is the fraction of ground-truth objects that pass, in [0, 1]; a missing prediction
  fails every threshold.
- Average precision (VOC, as NOCS ``compute_ap_from_matches_scores``) ranks the predictions by
  score; a passing prediction is a true positive, any other a false positive, and recall is over
  all ground-truth objects. Predictions with equal scores are taken as one block (precision and
  recall are evaluated only after the whole block), so the value does not depend on the order in
  which the objects were added; NOCS instead orders ties by ``np.argsort``. With distinct scores
  the two agree exactly.
"""

from __future__ import annotations

import numpy as np


def passes_above(values: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """(T, N) bool: ``values[n] > thresholds[t]`` (IoU-style). values (N,), thresholds (T,)."""
    return np.asarray(values, np.float64)[None, :] > np.asarray(thresholds, np.float64)[:, None]


def passes_below(values: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """(T, N) bool: ``values[n] <= thresholds[t]`` (error-style). values (N,), thresholds (T,)."""
    return np.asarray(values, np.float64)[None, :] <= np.asarray(thresholds, np.float64)[:, None]


def accuracy(passes: np.ndarray) -> np.ndarray:
    """Fraction of objects that pass, (T, N) bool -> (T,) in [0, 1]; NaN where N == 0."""
    p = np.asarray(passes, bool)
    if p.shape[-1] == 0:
        return np.full(p.shape[:-1], np.nan)
    return p.mean(axis=-1)


def average_precision(scores: np.ndarray, true_positive: np.ndarray, n_gt: int) -> float:
    """VOC average precision (monotone precision envelope, area over recall).

    Args:
        scores: (P,) confidence of each prediction.
        true_positive: (P,) bool, whether each prediction is a true positive.
        n_gt: number of ground-truth objects (the recall denominator), >= the number of true positives.
    Returns:
        AP in [0, 1]; NaN when ``n_gt == 0``.
    """
    if n_gt <= 0:
        return float("nan")
    s = np.asarray(scores, np.float64)
    tp = np.asarray(true_positive, bool)
    if s.size == 0:
        return 0.0
    order = np.argsort(-s, kind="stable")
    s, tp = s[order], tp[order]
    # The last index of each block of equal scores: precision and recall are read there only.
    block_end = np.flatnonzero(np.r_[s[1:] != s[:-1], True])
    cum_tp = np.cumsum(tp)[block_end]
    precision = cum_tp / (block_end + 1.0)
    recall = cum_tp / float(n_gt)
    precision = np.concatenate([[0.0], precision, [0.0]])
    recall = np.concatenate([[0.0], recall, [1.0]])
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    steps = np.flatnonzero(recall[1:] != recall[:-1]) + 1
    return float(np.sum((recall[steps] - recall[steps - 1]) * precision[steps]))


def average_precision_curve(scores: np.ndarray, passes: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """AP at every threshold.

    Args:
        scores: (N,) score of each ground-truth object's prediction.
        passes: (T, N) bool, whether each object's prediction passes each threshold.
        predicted: (N,) bool, False for objects that got no prediction (they count in the recall only).
    Returns:
        (T,) AP values; NaN when N == 0.
    """
    pred = np.asarray(predicted, bool)
    p = np.asarray(passes, bool)
    n_gt = pred.size
    return np.array([average_precision(np.asarray(scores)[pred], row[pred], n_gt) for row in p])
