"""The detector's second stage: a classifier of depth crops that re-scores the first stage's boxes.

Why a second stage: the FCOS first stage reads the whole frame at 320 px, where an object under 64 px in a
640 x 480 frame is a few cells of its finest level, and a mug whose handle is small is a can. It finds
the objects but splits its confidence between categories. The classifier reads each box at its own
resolution (shared/detection/crops.py) and names the category, or background; docs/detection.md has
the measurements that chose it.

CONVENTIONS
- Classes: ``config.categories`` in order, then background (the last index).
- :func:`rescore`: boxes (N, 4) xyxy, first-stage scores (N,) and labels (N,) as the first stage gives them,
  class probabilities (N, C + 1); returns the same boxes and labels with the scores of
  :class:`~fsnet.shared.detection.config.CropClassifierConfig` (``sqrt(o * p)``), highest first.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn
from torch.fx.experimental.optimization import fuse
from torchvision.models import mobilenet_v3_small
from torchvision.ops import box_iou

from fsnet.shared.detection.config import CropClassifierConfig
from fsnet.shared.detection.crops import depth_crops

#: The attribute under which a first-stage network carries its second stage (its weights are saved
#: under this prefix in the detector's model.safetensors).
CLASSIFIER_ATTRIBUTE = "crop_classifier"


def build_crop_classifier(config: CropClassifierConfig) -> nn.Module:
    """A randomly initialised classifier of ``config`` (torch's default initialisation, seeded by the caller)."""
    return mobilenet_v3_small(weights=None, num_classes=config.num_classes)


def attach_classifier(first_stage: nn.Module, config: CropClassifierConfig) -> nn.Module:
    """``first_stage`` carrying a new classifier of ``config`` (returned) as its second stage."""
    classifier = build_crop_classifier(config)
    first_stage.add_module(CLASSIFIER_ATTRIBUTE, classifier)
    return classifier


def inference_classifier(classifier: nn.Module) -> nn.Module:
    """An eval-mode copy of ``classifier`` for serving: each convolution's batch norm folded into it
    (``torch.fx``) and channels-last memory. At a dozen 64 px crops the network's time is mostly per-op
    overhead, which this nearly halves (docs/detection.md); the outputs agree to float rounding (tested)."""
    fused = fuse(copy.deepcopy(classifier).eval())
    return fused.to(memory_format=torch.channels_last)


def crop_probabilities(classifier: nn.Module, depth_m: np.ndarray, boxes_xyxy: torch.Tensor, fx_px: float,
                       config: CropClassifierConfig) -> torch.Tensor:
    """(N, C + 1) class probabilities of the crops of ``boxes_xyxy``, in the classifier's current mode.

    Identical boxes are cropped and classified once: FCOS regresses one box per location for every
    class, so the hedges of one location (the same box under two categories) share it."""
    if len(boxes_xyxy) == 0:
        return torch.zeros((0, config.num_classes))
    unique, inverse = torch.unique(boxes_xyxy, dim=0, return_inverse=True)
    crops = depth_crops(depth_m, unique, fx_px, config).contiguous(memory_format=torch.channels_last)
    return torch.softmax(classifier(crops), dim=1)[inverse]


def overlap_evidence(boxes_xyxy: torch.Tensor, scores: torch.Tensor, overlap_iou: float) -> torch.Tensor:
    """(N,) the best score among the boxes overlapping each box at IoU >= ``overlap_iou`` (itself included)."""
    if len(boxes_xyxy) == 0:
        return scores.clone()
    near = box_iou(boxes_xyxy, boxes_xyxy) >= overlap_iou
    near |= torch.eye(len(boxes_xyxy), dtype=torch.bool)  # a zero-area box overlaps nothing, not even itself
    return torch.where(near, scores[None, :], torch.zeros_like(scores)[None, :]).amax(dim=1)


def rescore(boxes_xyxy: torch.Tensor, scores: torch.Tensor, labels: torch.Tensor, probabilities: torch.Tensor,
            config: CropClassifierConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The first stage's boxes with their second-stage scores, highest first (see CONVENTIONS)."""
    evidence = overlap_evidence(boxes_xyxy, scores, config.overlap_iou)
    category_probability = probabilities[torch.arange(len(labels)), labels]
    final = torch.sqrt(evidence * category_probability)
    order = torch.argsort(final, descending=True, stable=True)
    return boxes_xyxy[order], final[order], labels[order]


def worth_classifying(boxes_xyxy: torch.Tensor, scores: torch.Tensor, min_score: float,
                      config: CropClassifierConfig) -> torch.Tensor:
    """Indices of the boxes whose final score can reach ``min_score``. As ``p <= 1``, a box whose overlap
    evidence ``o`` is under ``min_score ** 2`` cannot, so it needs no crop; and the box that gives a kept
    box its evidence has at least that evidence itself, so :func:`rescore` on the kept boxes alone gives
    them the scores it would give them among all (exact, not an approximation)."""
    evidence = overlap_evidence(boxes_xyxy, scores, config.overlap_iou)
    return torch.nonzero(evidence >= min_score ** 2).flatten()
