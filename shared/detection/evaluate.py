"""A detector scored on annotated frames: what it found per frame, and COCO AP over them.

The ground truth of a frame is its annotated objects with at least ``min_visible_pixels`` visible
pixels (the objects the pose pipeline would pose, shared/data/samples.py). A detection of one of the
smaller objects counts as a false positive: they are rare (under 1 % of objects on the test splits)
and the detector never learns them.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from fsnet.shared.data.samples import SampleConfig
from fsnet.shared.detection.detector import Detection, Detector
from fsnet.shared.detection.metrics import DetectionAP, ImageDetections, detection_ap
from fsnet.shared.messages import Frame


def image_detections(frame: Frame, found: list[Detection],
                     min_visible_pixels: int = SampleConfig.min_visible_pixels) -> ImageDetections:
    """A frame's ground truth beside what a detector found in it."""
    gt = [o for o in frame.meta.objects if o.bbox_xyxy is not None and o.visible_pixels >= min_visible_pixels]
    return ImageDetections(
        gt_boxes_xyxy=np.array([o.bbox_xyxy for o in gt], dtype=np.float64).reshape(-1, 4),
        gt_categories=[o.category for o in gt],
        det_boxes_xyxy=np.array([d.bbox_xyxy for d in found], dtype=np.float64).reshape(-1, 4),
        det_categories=[d.category for d in found],
        det_scores=np.array([d.score for d in found], dtype=np.float64))


def detect_frames(detector: Detector, frames: Iterable[Frame]) -> Iterator[tuple[Frame, list[Detection]]]:
    for frame in frames:
        yield frame, detector.detect(frame.rgb, frame.depth_m, fx_px=frame.meta.intrinsics.fx)


def evaluate_detector(detector: Detector, frames: Iterable[Frame],
                      min_visible_pixels: int = SampleConfig.min_visible_pixels) -> DetectionAP:
    """COCO AP50 and AP of ``detector`` on ``frames`` (every detection the network keeps)."""
    return detection_ap([image_detections(frame, found, min_visible_pixels)
                         for frame, found in detect_frames(detector, frames)])
