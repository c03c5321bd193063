"""``fsnet bench eval``: the exact 3D IoU and the whole per-object evaluation, on seeded synthetic poses.

Ground-truth boxes of REAL275's six categories in turn (their mean sizes, each extent scaled by
0.8 to 1.2, 0.5 to 1.5 m in front of the camera) and predictions that err as a trained network
does: a few degrees of rotation (and any spin about Y for a symmetric object), a centimetre or two,
a tenth of each extent. A mug shows its handle in every other frame.

- ``iou_ms_pair``: one :func:`box_iou_3d`, milliseconds;
- ``iou_ms_symmetric``: one :func:`symmetric_box_iou_3d` (the sweep of spins about Y), milliseconds;
- ``eval_objects_per_s``: objects scored as ``fsnet eval`` scores them: every object through
  :meth:`PoseEvaluator.add_estimate` (all errors, the exact, legacy and AABB IoUs), then the
  summary (curves, APs); ``eval_symmetric_fraction`` of them symmetric;
- ``iou_first_call_s``: the process's first :func:`box_iou_3d`, which loads the compiled kernels
  from numba's cache (or compiles them, a few seconds, when the cache is missing or stale).

Times are the best of the repeats (the machine's capacity; on a shared machine the median mostly
measures the neighbours).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from fsnet.shared.categories import CATEGORIES, mean_size_m
from fsnet.shared.evaluation.accumulator import PoseEvaluator
from fsnet.shared.evaluation.box_iou import box_iou_3d
from fsnet.shared.evaluation.symmetric_iou import symmetric_box_iou_3d, y_rotation
from fsnet.shared.geometry.rotations import axis_angle_to_matrix, random_rotations
from fsnet.shared.messages.frame import ObjectAnnotation
from fsnet.shared.messages.pose import ObjectPose, object_pose

#: How far predictions are from the ground truth: rotation (deg), translation (m), relative size, per axis.
ROT_ERR_DEG, TRANS_ERR_M, SIZE_REL_ERR = 5.0, 0.015, 0.1


def synthetic_pairs(n: int, seed: int = 0) -> list[tuple[ObjectPose, ObjectAnnotation]]:
    """``n`` (prediction, ground truth) message pairs as described in the module docstring."""
    rng = np.random.default_rng(seed)
    rotations = random_rotations(n, rng)
    pairs = []
    for i in range(n):
        category = CATEGORIES[i % len(CATEGORIES)]
        size = mean_size_m(category) * rng.uniform(0.8, 1.2, size=3)
        t = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.5, 1.5)])
        gt = ObjectAnnotation(instance_id=i % 65535 + 1, category=category, mesh_id=f"bench/{category}",
                              rotation=rotations[i].tolist(), translation_m=t.tolist(), size_m=size.tolist(),
                              bbox_xyxy=(0.0, 0.0, 10.0, 10.0), visible_fraction=1.0, visible_pixels=100,
                              handle_visible=(i // len(CATEGORIES)) % 2 == 0 if category == "mug" else None)
        tilt = axis_angle_to_matrix(rng.normal(size=3) * np.radians(ROT_ERR_DEG / np.sqrt(3)))
        spin = y_rotation(rng.uniform(0, 2 * np.pi)) if gt.symmetric_about_y() else np.eye(3)
        pred = object_pose(category, float(rng.uniform(0.5, 1.0)), [0.0, 0.0, 10.0, 10.0], rotations[i] @ spin @ tilt,
                           t + rng.normal(scale=TRANS_ERR_M / np.sqrt(3), size=3),
                           size * (1 + rng.normal(scale=SIZE_REL_ERR, size=3)).clip(0.5, 1.5),
                           instance_id=gt.instance_id)
        pairs.append((pred, gt))
    return pairs


def _box_args(pred: ObjectPose, gt: ObjectAnnotation) -> tuple[np.ndarray, ...]:
    return (np.asarray(pred.rotation), np.asarray(pred.translation_m), np.asarray(pred.size_m),
            gt.rotation_matrix(), np.asarray(gt.translation_m), np.asarray(gt.size_m))


def best_seconds_per_item(fn: Callable[[object], object], items: list, repeats: int) -> float:
    """The best over ``repeats`` passes of the mean time of ``fn(item)`` over ``items``, seconds."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for item in items:
            fn(item)
        best = min(best, (time.perf_counter() - start) / len(items))
    return best


def _evaluate(pairs: list[tuple[ObjectPose, ObjectAnnotation]]) -> dict:
    evaluator = PoseEvaluator()
    for index, (pred, gt) in enumerate(pairs):
        evaluator.add_estimate(pred, gt, key=f"bench/{index}")
    return evaluator.summary()


def run_eval_bench(objects: int = 300, repeats: int = 3, seed: int = 0,
                   progress: Callable[[str], None] | None = None) -> dict[str, float]:
    """Run the evaluation benchmark; returns the ``--json`` figures (see the module docstring).

    Args:
        objects: synthetic objects (half of them, or so, symmetric), each timed ``repeats`` times.
        repeats: timed passes (best of).
        seed: seed of the synthetic poses.
        progress: called with one line of text per measurement.
    """
    say = progress or (lambda _line: None)
    pairs = synthetic_pairs(objects, seed)
    boxes = [_box_args(pred, gt) for pred, gt in pairs]
    symmetric = [b for b, (_, gt) in zip(boxes, pairs, strict=True) if gt.symmetric_about_y()]
    start = time.perf_counter()
    box_iou_3d(*boxes[0])
    figures = {"iou_first_call_s": time.perf_counter() - start}
    say(f"iou_first_call_s {figures['iou_first_call_s']:.2f}: the process's first exact IoU (numba kernels loaded "
        "or compiled), s")
    symmetric_box_iou_3d(*symmetric[0])
    # A pass over the pairs lasts a millisecond or two, shorter than a time slice of a busy machine: more passes.
    figures["iou_ms_pair"] = 1e3 * best_seconds_per_item(lambda b: box_iou_3d(*b), boxes, 20 * repeats)
    say(f"iou_ms_pair {figures['iou_ms_pair']:.4f}: the exact IoU of a box pair, ms")
    figures["iou_ms_symmetric"] = 1e3 * best_seconds_per_item(lambda b: symmetric_box_iou_3d(*b), symmetric, repeats)
    say(f"iou_ms_symmetric {figures['iou_ms_symmetric']:.3f}: the exact IoU of a symmetric object (sweep about Y), ms")
    seconds = best_seconds_per_item(_evaluate, [pairs], repeats)
    figures["eval_objects_per_s"] = objects / seconds
    figures["eval_symmetric_fraction"] = len(symmetric) / objects
    say(f"eval_objects_per_s {figures['eval_objects_per_s']:.0f}: objects scored as fsnet eval scores them "
        f"({100 * figures['eval_symmetric_fraction']:.0f}% symmetric)")
    figures["objects"] = float(objects)
    return figures
