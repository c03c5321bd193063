"""The detector as the pose pipeline uses it: a frame in, scored category boxes out.

CONVENTIONS
- Boxes are float xyxy pixels of the frame given, x right, y down (shared/detection/model.py).
- Detections come sorted by descending score; ``min_score`` and ``max_objects`` cut that list.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fsnet.shared.detection.checkpoint import config_from_detector_json, load_detector
from fsnet.shared.detection.model import image_tensor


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
        self.version = version  # set by who knows it (an announcement); else derived from the metadata
        self.description = description
        self.config = config_from_detector_json(description, source)
        self.source = source
        self._lock = threading.Lock()

    @classmethod
    def load(cls, path: str | Path) -> Detector:
        model, description = load_detector(path)
        return cls(model, description, str(path))

    def detect(self, rgb: np.ndarray | None, depth_m: np.ndarray | None, *, min_score: float = 0.0,
               max_objects: int | None = None) -> list[Detection]:
        """Detections in one frame: rgb uint8 (H, W, 3) and/or depth float32 (H, W) metres, as the
        detector's input needs; highest score first."""
        image = image_tensor(rgb, depth_m, self.config)
        with self._lock, torch.inference_mode():
            out = self.model([image])[0]
        order = torch.argsort(out["scores"], descending=True, stable=True)
        categories = self.config.categories
        found = [Detection(categories[int(out["labels"][i])],
                           tuple(float(v) for v in out["boxes"][i]), float(out["scores"][i]))
                 for i in order.tolist() if float(out["scores"][i]) >= min_score]
        return found[:max_objects] if max_objects is not None else found
