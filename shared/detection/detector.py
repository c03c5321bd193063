"""The detector as the pose pipeline uses it: a frame in, scored category boxes out.

CONVENTIONS
- Boxes are float xyxy pixels of the frame given, x right, y down (shared/detection/model.py).
- Detections come sorted by descending score; ``min_score`` and ``max_objects`` cut that list.
- A two-stage detector (one whose folder carries a crop classifier, shared/detection/classifier.py)
  re-scores the first stage's boxes; it needs the camera's ``fx_px`` to know the crops' size in metres.
"""

from __future__ import annotations

import copy
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fsnet.shared.detection.checkpoint import classifier_from_detector_json, config_from_detector_json, load_detector
from fsnet.shared.detection.classifier import (
    CLASSIFIER_ATTRIBUTE,
    crop_probabilities,
    inference_classifier,
    rescore,
    worth_classifying,
)
from fsnet.shared.detection.model import image_tensor

#: The focal length of :meth:`Detector.warm_up`'s blank frame (any positive value does).
WARM_UP_FX_PX = 500.0


@dataclass(frozen=True)
class Detection:
    category: str
    bbox_xyxy: tuple[float, float, float, float]
    score: float


class Detector:
    """A loaded detector. ``detect`` is safe to call from several threads (one forward at a time)."""

    def __init__(self, model: torch.nn.Module, description: dict[str, Any], source: str = "memory",
                 version: str | None = None):
        self.model = model.eval()
        # Served through a channels-last copy, about 5 % faster on this CPU; the caller's module is left as it is.
        self._network = copy.deepcopy(self.model).to(memory_format=torch.channels_last)
        self.version = version  # set by who knows it (an announcement); else derived from the metadata
        self.description = description
        self.config = config_from_detector_json(description, source)
        self.classifier_config = classifier_from_detector_json(description, source)
        self._classifier = (inference_classifier(getattr(model, CLASSIFIER_ATTRIBUTE))
                            if self.classifier_config is not None else None)
        self.source = source
        self._lock = threading.Lock()

    @classmethod
    def load(cls, path: str | Path) -> Detector:
        model, description = load_detector(path)
        return cls(model, description, str(path))

    def warm_up(self, height: int, width: int) -> None:
        """Run every stage once on a blank frame (a candidate that cannot is refused before it serves)."""
        blank_depth = np.zeros((height, width), np.float32)
        self.detect(np.zeros((height, width, 3), np.uint8), blank_depth, fx_px=WARM_UP_FX_PX)
        if self.classifier_config is not None:
            with self._lock, torch.inference_mode():
                crop_probabilities(self._classifier, blank_depth,
                                   torch.tensor([[0.0, 0.0, width, height]]), WARM_UP_FX_PX, self.classifier_config)

    def _candidate_floor(self, min_score: float) -> float:
        """The lowest first-stage score that can still end at ``min_score``: the score itself for one stage,
        its square for two (see :func:`worth_classifying`)."""
        return min_score ** 2 if self.classifier_config is not None else min_score

    def _first_stage(self, image: torch.Tensor, floor: float) -> dict[str, torch.Tensor]:
        """FCOS on one image, its candidates under ``floor`` dropped before decoding and NMS. That gives the
        boxes at or above ``floor`` that the network's own threshold would: NMS only ever suppresses a box by
        a higher-scored one, and its output is cut to ``max_detections`` highest first."""
        network = self._network
        # The network keeps scores strictly above its threshold; a hair under the floor keeps one equal to it.
        network.score_thresh = max(self.config.score_threshold, floor * (1 - 1e-6))
        try:
            return network([image])[0]
        finally:
            network.score_thresh = self.config.score_threshold

    @property
    def needs_focal_length(self) -> bool:
        """Whether :meth:`detect` needs ``fx_px`` (a two-stage detector does)."""
        return self.classifier_config is not None

    def detect(self, rgb: np.ndarray | None, depth_m: np.ndarray | None, *, fx_px: float | None = None,
               min_score: float = 0.0, max_objects: int | None = None) -> list[Detection]:
        """Detections in one frame: rgb uint8 (H, W, 3) and/or depth float32 (H, W) metres, as the
        detector's input needs, and the focal length along x (pixels) for a two-stage detector; highest
        score first."""
        if self.needs_focal_length and fx_px is None:
            raise ValueError(f"the detector {self.source} re-scores its boxes at their size in metres and needs "
                             "the camera's focal length fx_px")
        image = image_tensor(rgb, depth_m, self.config)
        with self._lock, torch.inference_mode():
            out = self._first_stage(image, self._candidate_floor(min_score))
            boxes, scores, labels = out["boxes"], out["scores"], out["labels"]
            if self.classifier_config is not None:
                keep = worth_classifying(boxes, scores, min_score, self.classifier_config)
                boxes, scores, labels = boxes[keep], scores[keep], labels[keep]
                probabilities = crop_probabilities(self._classifier, depth_m, boxes, fx_px, self.classifier_config)
                boxes, scores, labels = rescore(boxes, scores, labels, probabilities, self.classifier_config)
        order = torch.argsort(scores, descending=True, stable=True)
        categories = self.config.categories
        found = [Detection(categories[int(labels[i])], tuple(float(v) for v in boxes[i]), float(scores[i]))
                 for i in order.tolist() if float(scores[i]) >= min_score]
        return found[:max_objects] if max_objects is not None else found
