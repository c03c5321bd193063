"""Detector training samples streamed from BOP folders: one frame read per sample, never the whole set.

CONVENTIONS
- A sample is ``(image, target)``: image float32 (C, H', W') at the network's input size (the frame
  scaled so its longer side is ``max_side_px``, bilinear, as the network's own transform scales it);
  target ``{"boxes": float32 (N, 4) xyxy pixels of that image, "labels": int64 (N,)}`` with
  ``label = category index`` (shared/detection/model.py).
- Boxes are the visible-mask boxes of the annotated objects (``ObjectAnnotation.bbox_xyxy``, pixel
  edges, so a one-pixel object is one pixel wide). Distractors are never labelled.
- Sample ``p`` of a run reads the frame and augments with the seed that shared/data/steps.py gives
  it (:class:`StepBatches`): both derive from the seed alone, so a resumed run sees exactly what the
  uninterrupted one would have.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as nnf
from torch.utils.data import Dataset

from fsnet.shared.bop.frames import BopFrames
from fsnet.shared.bop.reader import ObjectMapping
from fsnet.shared.data.steps import SampleKey
from fsnet.shared.detection.augment import augment
from fsnet.shared.detection.config import DetectorConfig, DetectorTrainConfig
from fsnet.shared.detection.model import image_tensor
from fsnet.shared.messages import Frame

Target = dict[str, torch.Tensor]


def network_scale(height: int, width: int, config: DetectorConfig) -> float:
    """The factor the network's transform scales a (height, width) frame by (its longer side to max_side_px)."""
    return config.max_side_px / max(height, width)


def resize_to_network(image: torch.Tensor, config: DetectorConfig) -> tuple[torch.Tensor, tuple[float, float]]:
    """``image`` (C, H, W) scaled as torchvision's ``GeneralizedRCNNTransform`` scales it, and the actual
    (y, x) factors after rounding to whole pixels."""
    _, height, width = image.shape
    scaled = nnf.interpolate(image[None], scale_factor=network_scale(height, width, config), mode="bilinear",
                             recompute_scale_factor=True, align_corners=False)[0]
    return scaled, (scaled.shape[1] / height, scaled.shape[2] / width)


def frame_targets(frame: Frame, config: DetectorConfig, min_visible_pixels: int) -> tuple[Target, int]:
    """Boxes and labels of a frame's annotated objects in its own pixels, and how many were left out
    for showing fewer than ``min_visible_pixels`` pixels."""
    boxes, labels, small = [], [], 0
    for obj in frame.meta.objects:
        if obj.bbox_xyxy is None or obj.visible_pixels < min_visible_pixels:
            small += 1
            continue
        if obj.category not in config.categories:
            continue
        boxes.append(obj.bbox_xyxy)
        labels.append(config.categories.index(obj.category))
    target = {"boxes": torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
              "labels": torch.tensor(labels, dtype=torch.int64)}
    return target, small


class DetectionFrames(Dataset):
    """The frames of BOP datasets as detector samples, indexed by :class:`SampleKey`.

    Args:
        folders: BOP dataset folders (or split folders); every split with complete scenes is read.
        config: the run's config (the network's input, augmentation, label filter).
        category_map: for public BOP datasets without our sidecar (shared/bop/reader.py).
    """

    def __init__(self, folders: Sequence[Path], config: DetectorTrainConfig,
                 category_map: dict[int, ObjectMapping] | None = None):
        self.config = config
        # A depth detector never reads colour: not decoding it saves the DataLoader worker a third of
        # the pixels, on cores it shares with the training.
        self._frames = BopFrames(folders, category_map, colour=config.model.input != "depth")

    def __len__(self) -> int:
        return len(self._frames)

    def frame(self, index: int) -> Frame:
        return self._frames[index]

    def __getitem__(self, key: SampleKey) -> tuple[torch.Tensor, Target, int]:
        """The sample of ``key``, and the number of objects left unlabelled as too small."""
        frame = self.frame(key.frame)
        model = self.config.model
        full = image_tensor(frame.rgb, frame.depth_m, model)
        image, (sy, sx) = resize_to_network(full, model)
        target, small = frame_targets(frame, model, self.config.min_visible_pixels)
        boxes = target["boxes"] * torch.tensor([sx, sy, sx, sy])
        labels = target["labels"]
        if key.augment_seed is not None:
            generator = torch.Generator().manual_seed(key.augment_seed)
            image, boxes, labels = augment(image, boxes, labels, model.input, self.config.augment, generator)
        return image, {"boxes": boxes, "labels": labels}, small


def collate(samples: list[tuple[torch.Tensor, Target, int]]) -> tuple[list[torch.Tensor], list[Target], int]:
    """A batch as torchvision detection models take it: a list of images, a list of targets."""
    return [s[0] for s in samples], [s[1] for s in samples], sum(s[2] for s in samples)
