"""Evaluate pose estimates against annotated frames and write the report: the one call behind ``fsnet eval``.

Pairing rule: each :class:`ObjectPose` of a frame's :class:`PoseEstimate` carries the
``instance_id`` of the ground-truth object it was asked for (with ground-truth or jittered 2D
boxes there is one detection per object). Every ground-truth object that is visible
(``bbox_xyxy`` is not None) or was asked for is evaluated; a visible object with no pose, or with a
failed one, counts as missing, so skipping hard objects cannot raise the accuracy. Objects that
are never visible and were not asked for are left out.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from pathlib import Path

from tqdm import tqdm

from fsnet.shared.evaluation.accumulator import PoseEvaluator
from fsnet.shared.evaluation.errors import ObjectErrors
from fsnet.shared.evaluation.overlay import Overlay, overlay_from_frame
from fsnet.shared.evaluation.report import write_report
from fsnet.shared.messages.frame import Frame
from fsnet.shared.messages.pose import PoseEstimate


def add_frame(evaluator: PoseEvaluator, frame: Frame, estimate: PoseEstimate) -> dict[int, ObjectErrors]:
    """Add every evaluated object of one frame to ``evaluator``; returns the records by instance id.

    Raises:
        ValueError: for a pose without ``instance_id``, one naming no object of the frame, or two
            poses for the same object.
    """
    gts = {gt.instance_id: gt for gt in frame.meta.objects}
    poses = {}
    for pose in estimate.objects:
        if pose.instance_id is None:
            raise ValueError("every ObjectPose must carry the instance_id of its ground-truth object")
        if pose.instance_id not in gts:
            raise ValueError(f"pose for instance {pose.instance_id}, which frame {frame.meta.seq} does not have")
        if pose.instance_id in poses:
            raise ValueError(f"two poses for instance {pose.instance_id} in frame {frame.meta.seq}")
        poses[pose.instance_id] = pose
    records = {}
    for instance_id, gt in gts.items():
        pred = poses.get(instance_id)
        if pred is None and gt.bbox_xyxy is None:
            continue
        key = f"{frame.meta.source_id}/{frame.meta.seq}/{instance_id}"
        records[instance_id] = evaluator.add_estimate(pred, gt, key=key)
    return records


def _overlay_name(frame: Frame) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", f"{frame.meta.source_id}_{frame.meta.seq:06d}").lstrip(".")


def evaluate_frames(pairs: Iterable[tuple[Frame, PoseEstimate]], out_dir: str | Path, *, n_overlays: int = 8,
                    overlay_stride: int = 1, total: int | None = None, progress: bool = True,
                    title: str = "Evaluation", evaluator: PoseEvaluator | None = None,
                    extra: Callable[[], dict] | None = None) -> tuple[dict, list[Path]]:
    """Score every (frame, estimate) pair, then write metrics.json, metrics.md, plots and overlays.

    Args:
        pairs: the frames with their ground truth and the estimates made for them, in a fixed order.
        out_dir: report directory (see shared/evaluation/report.py).
        n_overlays: how many frames to draw; frames 0, s, 2s, ... with ``s = overlay_stride``.
        overlay_stride: spacing of the drawn frames (e.g. ``total // n_overlays`` to spread them).
        total: number of pairs, for the progress bar only.
        progress: show a progress bar (on stderr).
        title: heading of metrics.md.
        evaluator: an evaluator to add to (e.g. with another ``sweep_step_deg``); a new one by default.
        extra: called once every pair is scored, more summary entries: the summary of the 2D detections
            (``detection``) and of the NOCS protocol (``nocs_protocol``) that shared/evaluation/run.py keeps.
    Returns:
        ``(summary, paths)``: the summary dict and the files written.
    """
    ev = evaluator if evaluator is not None else PoseEvaluator()
    overlays: list[Overlay] = []
    for index, (frame, estimate) in enumerate(tqdm(pairs, total=total, disable=not progress, unit="frame",
                                                   desc="evaluating")):
        records = add_frame(ev, frame, estimate)
        if len(overlays) < n_overlays and index % max(overlay_stride, 1) == 0 and records:
            overlays.append(overlay_from_frame(_overlay_name(frame), frame, estimate.objects, records))
    summary = ev.summary()
    if extra is not None:
        summary.update(extra())
    return summary, write_report(summary, out_dir, overlays, title=title)
