"""The detector's configs: the network (:class:`DetectorConfig`) and its training (:class:`DetectorTrainConfig`).

Both are saved beside every checkpoint (``model.json`` holds the network's, ``train_state.json`` the
training's), so a detector folder always says how to rebuild the network that reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.config import Config, bounded
from fsnet.shared.data.samples import SampleConfig

#: What the network sees: colour, depth, or both stacked (docs/detection.md says which measured best).
DetectorInput = Literal["rgb", "depth", "rgbd"]
Backbone = Literal["mobilenet_v3_small", "mobilenet_v3_large"]

#: Channels each input kind feeds the network, in order.
INPUT_CHANNELS: dict[str, tuple[str, ...]] = {"rgb": ("r", "g", "b"), "depth": ("depth",),
                                              "rgbd": ("r", "g", "b", "depth")}


@dataclass(frozen=True)
class DetectorConfig(Config):
    """A torchvision FCOS detector over a MobileNetV3 feature pyramid, trained from scratch.

    Attributes:
        categories: the classes, in label order (label ``i`` is ``categories[i]``).
        input: the image channels the network reads (:data:`INPUT_CHANNELS`).
        backbone: torchvision MobileNetV3 trunk, built with ``weights=None`` (nothing is downloaded).
        max_side_px: the network input's longer side; a 640 x 480 frame is read at 320 x 240.
        fpn_channels: channels of every pyramid level and of the head (a multiple of 32: the head's
            GroupNorm uses 32 groups).
        head_convs: convolutions in each head branch before its predictor.
        rgb_mean, rgb_std: per-channel normalisation of colour in [0, 1].
        depth_mean_m, depth_std_m: normalisation of depth in metres (0 = no measurement).
        score_threshold: detections below this score are dropped inside the network.
        nms_iou: IoU of torchvision's class-wise NMS.
        max_detections: detections kept per image after NMS.
        topk_candidates: candidates per pyramid level before NMS.
    """

    categories: tuple[str, ...] = CATEGORIES
    input: DetectorInput = "depth"
    backbone: Backbone = "mobilenet_v3_small"
    max_side_px: int = bounded(320, ge=64, le=2048)
    fpn_channels: int = bounded(64, ge=32, le=512)
    head_convs: int = bounded(2, ge=1, le=8)
    rgb_mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    rgb_std: tuple[float, float, float] = bounded((0.229, 0.224, 0.225), gt=0)
    depth_mean_m: float = bounded(1.0, ge=0)
    depth_std_m: float = bounded(0.5, gt=0)
    score_threshold: float = bounded(0.05, ge=0, le=1)
    nms_iou: float = bounded(0.6, gt=0, le=1)
    max_detections: int = bounded(50, ge=1, le=1000)
    topk_candidates: int = bounded(300, ge=1, le=10_000)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.categories or len(set(self.categories)) != len(self.categories):
            raise ValueError(f"DetectorConfig.categories must be distinct and not empty, got {self.categories}")
        if self.fpn_channels % 32:
            raise ValueError(f"DetectorConfig.fpn_channels must be a multiple of 32, got {self.fpn_channels}")

    @property
    def in_channels(self) -> int:
        return len(INPUT_CHANNELS[self.input])

    @property
    def num_classes(self) -> int:
        """The network's class count. FCOS scores each class with its own sigmoid and marks background
        by no class at all, so no label is spent on it (torchvision's docs assume one anyway)."""
        return len(self.categories)


@dataclass(frozen=True)
class DetectorAugmentConfig(Config):
    """Domain randomisation of the rendered frames (shared/detection/augment.py).

    Attributes:
        flip_probability: horizontal flip.
        zoom: (min, max) scale of a random zoom about a random centre (< 1 zooms out, padding with zeros).
        brightness, contrast, saturation: colour-jitter strengths (torchvision ``ColorJitter``).
        hue: hue jitter, at most 0.5, applied with ``hue_probability`` (its HSV round trip is the
            dearest colour step).
        noise_std: standard deviation of per-pixel Gaussian noise on colour in [0, 1], drawn up to this.
        blur_probability: a Gaussian blur of sigma up to 1.5 px (defocus, motion).
        grayscale_probability: colour dropped to grey.
        erase_probability: chance of each of up to three occluding rectangles (each 1-6 % of the
            image, random colour, its depth set to a random nearer value or to 0).
        depth_dropout_probability: chance of missing-depth blotches (as on dark and shiny surfaces).
        depth_scale: (min, max) of a global depth scale (calibration error).
    """

    flip_probability: float = bounded(0.5, ge=0, le=1)
    zoom: tuple[float, float] = bounded((0.7, 1.4), gt=0, le=4)
    brightness: float = bounded(0.4, ge=0, le=1)
    contrast: float = bounded(0.4, ge=0, le=1)
    saturation: float = bounded(0.5, ge=0, le=1)
    hue: float = bounded(0.1, ge=0, le=0.5)
    hue_probability: float = bounded(0.5, ge=0, le=1)
    noise_std: float = bounded(0.03, ge=0, le=0.5)
    blur_probability: float = bounded(0.2, ge=0, le=1)
    grayscale_probability: float = bounded(0.05, ge=0, le=1)
    erase_probability: float = bounded(0.3, ge=0, le=1)
    depth_dropout_probability: float = bounded(0.3, ge=0, le=1)
    depth_scale: tuple[float, float] = bounded((0.97, 1.03), gt=0, le=2)

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("zoom", "depth_scale"):
            low, high = getattr(self, name)
            if low > high:
                raise ValueError(f"DetectorAugmentConfig.{name} must be (min, max), got {(low, high)}")


@dataclass(frozen=True)
class DetectorTrainConfig(Config):
    """One detector training run.

    Attributes:
        steps: total optimiser steps (a resumed run's earlier ones included).
        batch_size: images per step.
        lr: AdamW peak learning rate, reached after ``warmup_steps`` and decayed along a cosine to
            ``lr * final_lr_fraction`` at ``steps``.
        min_visible_pixels: objects with fewer visible pixels (at the frame's own resolution) are left
            unlabelled, as the pose samples skip them (the same default, shared/data/samples.py); the
            run counts them.
        grad_clip_norm: gradients are clipped to this global norm (from-scratch training spikes).
        seed: seeds weights, frame order and every augmentation draw (per step and slot).
        checkpoint_every, keep_last: steps between checkpoints, and how many are kept.
        log_every: steps between rows of metrics.csv (the loss plot is redrawn every tenth row).
        workers: DataLoader worker processes that read and augment frames beside the training
            process (0: the training process reads them itself).
    """

    steps: int = bounded(6000, ge=1)
    batch_size: int = bounded(8, ge=1, le=1024)
    lr: float = bounded(1e-3, gt=0, le=1)
    weight_decay: float = bounded(1e-4, ge=0, le=1)
    warmup_steps: int = bounded(200, ge=0)
    final_lr_fraction: float = bounded(0.02, ge=0, le=1)
    grad_clip_norm: float = bounded(10.0, gt=0)
    min_visible_pixels: int = bounded(SampleConfig.min_visible_pixels, ge=0)
    seed: int = bounded(0, ge=0)
    checkpoint_every: int = bounded(500, ge=1)
    keep_last: int = bounded(3, ge=1)
    log_every: int = bounded(10, ge=1)
    workers: int = bounded(1, ge=0, le=64)
    model: DetectorConfig = field(default_factory=DetectorConfig)
    augment: DetectorAugmentConfig = field(default_factory=DetectorAugmentConfig)

    def lr_at(self, step: int) -> float:
        return warmup_cosine_lr(step, self.steps, self.lr, self.warmup_steps, self.final_lr_fraction)


def warmup_cosine_lr(step: int, steps: int, lr: float, warmup_steps: int, final_lr_fraction: float) -> float:
    """The learning rate of ``step``: a linear warm-up, then a cosine down to ``lr * final_lr_fraction``."""
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    span = max(1, steps - warmup_steps)
    progress = min(1.0, (step - warmup_steps) / span)
    floor = lr * final_lr_fraction
    return floor + (lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


@dataclass(frozen=True)
class CropClassifierConfig(Config):
    """The detector's second stage: a classifier of depth crops around the first stage's boxes.

    Each box becomes a square crop of ``context`` times its longer side about its centre, resampled to
    ``side_px``; the crop's channels are its depth relative to the crop's median (in units of
    ``depth_scale_m``, clipped at ``depth_clip``), whether depth was measured, and the crop's side in
    metres (over ``size_scale_m``), so the classifier sees shape and size at one resolution whatever the
    object's distance (shared/detection/crops.py). A box's final score is ``sqrt(o * p)``: ``o`` the best
    first-stage score among the boxes overlapping it at IoU >= ``overlap_iou`` (any category: the evidence
    that something is there), ``p`` the classifier's probability of the box's category.

    Attributes:
        categories: the classes, as the first stage's; the classifier adds background as the last class.
        backbone: torchvision classification trunk, built with ``weights=None``.
    """

    categories: tuple[str, ...] = CATEGORIES
    backbone: Literal["mobilenet_v3_small"] = "mobilenet_v3_small"
    side_px: int = bounded(64, ge=32, le=256)
    context: float = bounded(1.25, ge=1, le=3)
    depth_scale_m: float = bounded(0.1, gt=0, le=10)
    depth_clip: float = bounded(3.0, gt=0, le=100)
    size_scale_m: float = bounded(0.3, gt=0, le=100)
    overlap_iou: float = bounded(0.7, gt=0, le=1)

    @property
    def num_classes(self) -> int:
        """The categories and background."""
        return len(self.categories) + 1


@dataclass(frozen=True)
class CropClassifierTrainConfig(Config):
    """Training the second stage on the crops of a trained first stage (shared/detection/classifier_train.py).

    Each step reads ``batch_frames`` frames. Every annotated object gives its box and ``jitters - 1``
    jittered copies (centre moved by up to ``jitter_shift`` of the box, size scaled within
    ``jitter_scale``), labelled with its category; every box the first stage found with a score of at
    least ``mine_min_score`` gives a crop too: the category of the object it overlaps at IoU >=
    ``positive_iou``, background when it overlaps none at ``background_iou``, and nothing in between.

    Attributes:
        steps, lr, weight_decay, warmup_steps, final_lr_fraction: AdamW on the classifier alone
            (the first stage is frozen), the warm-up and cosine of :func:`warmup_cosine_lr`.
        label_smoothing: of the cross-entropy.
        flip_probability, depth_noise: a crop's horizontal flip, and Gaussian noise on its relative
            depth (in ``depth_scale_m`` units).
    """

    steps: int = bounded(1200, ge=1)
    batch_frames: int = bounded(8, ge=1, le=1024)
    lr: float = bounded(2e-3, gt=0, le=1)
    weight_decay: float = bounded(1e-4, ge=0, le=1)
    warmup_steps: int = bounded(100, ge=0)
    final_lr_fraction: float = bounded(0.02, ge=0, le=1)
    label_smoothing: float = bounded(0.05, ge=0, lt=1)
    jitters: int = bounded(3, ge=1, le=16)
    jitter_shift: float = bounded(0.1, ge=0, le=0.5)
    jitter_scale: tuple[float, float] = bounded((0.85, 1.2), gt=0, le=4)
    mine_min_score: float = bounded(0.1, ge=0, le=1)
    positive_iou: float = bounded(0.5, gt=0, le=1)
    background_iou: float = bounded(0.3, ge=0, le=1)
    flip_probability: float = bounded(0.5, ge=0, le=1)
    depth_noise: float = bounded(0.05, ge=0, le=10)
    min_visible_pixels: int = bounded(SampleConfig.min_visible_pixels, ge=0)
    seed: int = bounded(0, ge=0)
    checkpoint_every: int = bounded(500, ge=1)
    keep_last: int = bounded(3, ge=1)
    log_every: int = bounded(10, ge=1)
    workers: int = bounded(1, ge=0, le=64)
    model: CropClassifierConfig = field(default_factory=CropClassifierConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.jitter_scale[0] > self.jitter_scale[1]:
            raise ValueError(f"CropClassifierTrainConfig.jitter_scale must be (min, max), got {self.jitter_scale}")
        if self.background_iou > self.positive_iou:
            raise ValueError("CropClassifierTrainConfig.background_iou must not exceed positive_iou, got "
                             f"{self.background_iou} > {self.positive_iou}")

    def lr_at(self, step: int) -> float:
        return warmup_cosine_lr(step, self.steps, self.lr, self.warmup_steps, self.final_lr_fraction)
