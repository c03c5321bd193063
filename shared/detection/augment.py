"""Domain randomisation of rendered frames for the detector: geometry, colour, sensor and occluders.

CONVENTIONS
- Works on one network-size image: float32 (C, H, W) laid out as ``INPUT_CHANNELS[input]`` (colour in
  [0, 1], depth in metres, 0 = no measurement) with boxes float (N, 4) xyxy pixels and labels (N,).
- Every draw comes from the ``torch.Generator`` passed in, so a (seed, step, slot) triple always gives
  the same sample, in any worker process and after a resume.

The renders are clean in ways a camera is not: exact colours, sharp edges, complete depth. Each
randomisation below breaks one of those shortcuts; docs/detection.md lists them with their reasons.
"""

from __future__ import annotations

import math

import torch
from torchvision import tv_tensors
from torchvision.transforms.v2 import functional as F

from fsnet.shared.detection.config import INPUT_CHANNELS, DetectorAugmentConfig, DetectorInput

#: A box cut by the zoom keeps its label only when this much of its area stays inside the image.
MIN_KEPT_AREA_FRACTION = 0.3
#: ... and when both its sides stay at least this long (pixels of the network input).
MIN_BOX_SIDE_PX = 2.0


def _uniform(generator: torch.Generator, low: float, high: float) -> float:
    return low + (high - low) * float(torch.rand((), generator=generator))


def _chance(generator: torch.Generator, probability: float) -> bool:
    return probability > 0 and float(torch.rand((), generator=generator)) < probability


def augment(image: torch.Tensor, boxes: torch.Tensor, labels: torch.Tensor, input_kind: DetectorInput,
            config: DetectorAugmentConfig, generator: torch.Generator
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Randomised copies of ``image`` (C, H, W), ``boxes`` (N, 4) and ``labels`` (N,); boxes that leave
    the image (see :data:`MIN_KEPT_AREA_FRACTION`) are dropped with their labels."""
    channels = INPUT_CHANNELS[input_kind]
    image, boxes, labels = _zoom_and_flip(image, boxes, labels, config, generator)
    image = image.clone()
    if "r" in channels:
        image[:3] = _colour(image[:3], config, generator)
    if "depth" in channels:
        image[-1] = _depth(image[-1], config, generator)
    _occluders(image, channels, config, generator)
    return image, boxes, labels


def _zoom_and_flip(image: torch.Tensor, boxes: torch.Tensor, labels: torch.Tensor, config: DetectorAugmentConfig,
                   generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    _, height, width = image.shape
    low, high = config.zoom
    zoom = math.exp(_uniform(generator, math.log(low), math.log(high)))  # log-uniform: as likely in as out
    crop_h, crop_w = round(height / zoom), round(width / zoom)
    # The window's top-left anywhere that keeps the window over the image (zoom in) or the image in the
    # window (zoom out): both ranges are [min(0, d), max(0, d)] with d the size difference.
    top = round(_uniform(generator, min(0, height - crop_h), max(0, height - crop_h)))
    left = round(_uniform(generator, min(0, width - crop_w), max(0, width - crop_w)))
    canvas = (height, width)
    wrapped = tv_tensors.BoundingBoxes(boxes, format="XYXY", canvas_size=canvas)
    # No antialiasing, as the network's own resize has none: zoomed frames look like served ones.
    image = F.resized_crop(tv_tensors.Image(image), top, left, crop_h, crop_w, [height, width],
                           antialias=False).as_subclass(torch.Tensor)
    moved = F.resized_crop(wrapped, top, left, crop_h, crop_w, [height, width]).as_subclass(torch.Tensor)
    if _chance(generator, config.flip_probability):
        image = image.flip(-1)
        moved = torch.stack([width - moved[:, 2], moved[:, 1], width - moved[:, 0], moved[:, 3]], dim=1)
    unclipped_area = (moved[:, 2] - moved[:, 0]) * (moved[:, 3] - moved[:, 1])
    clipped = torch.stack([moved[:, 0].clamp(0, width), moved[:, 1].clamp(0, height),
                           moved[:, 2].clamp(0, width), moved[:, 3].clamp(0, height)], dim=1)
    sides = torch.stack([clipped[:, 2] - clipped[:, 0], clipped[:, 3] - clipped[:, 1]], dim=1)
    keep = ((sides >= MIN_BOX_SIDE_PX).all(dim=1)
            & (sides.prod(dim=1) >= MIN_KEPT_AREA_FRACTION * unclipped_area.clamp(min=1e-9)))
    return image, clipped[keep], labels[keep]


def _colour(rgb: torch.Tensor, config: DetectorAugmentConfig, generator: torch.Generator) -> torch.Tensor:
    """Exposure, white balance and lens: a camera's colours are never the renderer's."""
    jitters = [
        lambda x: F.adjust_brightness(x, _uniform(generator, 1 - config.brightness, 1 + config.brightness)),
        lambda x: F.adjust_contrast(x, _uniform(generator, 1 - config.contrast, 1 + config.contrast)),
        lambda x: F.adjust_saturation(x, _uniform(generator, 1 - config.saturation, 1 + config.saturation)),
    ]
    if _chance(generator, config.hue_probability):
        jitters.append(lambda x: F.adjust_hue(x, _uniform(generator, -config.hue, config.hue)))
    for i in torch.randperm(len(jitters), generator=generator).tolist():  # ColorJitter's random order
        rgb = jitters[i](rgb)
    if _chance(generator, config.grayscale_probability):
        rgb = F.rgb_to_grayscale(rgb, num_output_channels=3)
    if _chance(generator, config.blur_probability):
        sigma = _uniform(generator, 0.3, 1.5)
        rgb = F.gaussian_blur(rgb, kernel_size=[5, 5], sigma=[sigma, sigma])
    if config.noise_std > 0:
        std = _uniform(generator, 0.0, config.noise_std)
        rgb = rgb + std * torch.randn(rgb.shape, generator=generator)
    return rgb.clamp_(0.0, 1.0)


def _depth(depth_m: torch.Tensor, config: DetectorAugmentConfig, generator: torch.Generator) -> torch.Tensor:
    """Calibration error and missing returns: real depth is scaled a little wrong and full of holes."""
    depth_m = depth_m * _uniform(generator, *config.depth_scale)
    if _chance(generator, config.depth_dropout_probability):
        height, width = depth_m.shape
        for _ in range(int(torch.randint(1, 6, (), generator=generator))):
            h = max(1, round(_uniform(generator, 0.02, 0.15) * height))
            w = max(1, round(_uniform(generator, 0.02, 0.15) * width))
            top = int(torch.randint(0, height - h + 1, (), generator=generator))
            left = int(torch.randint(0, width - w + 1, (), generator=generator))
            depth_m[top:top + h, left:left + w] = 0.0
    return depth_m


def _occluders(image: torch.Tensor, channels: tuple[str, ...], config: DetectorAugmentConfig,
               generator: torch.Generator) -> None:
    """Flat rectangles in front of the scene, in place: objects stay labelled through partial occlusion."""
    _, height, width = image.shape
    for _ in range(3):
        if not _chance(generator, config.erase_probability):
            continue
        area = _uniform(generator, 0.01, 0.06) * height * width
        aspect = math.exp(_uniform(generator, math.log(0.3), math.log(3.3)))
        h = min(height, max(1, round(math.sqrt(area / aspect))))
        w = min(width, max(1, round(math.sqrt(area * aspect))))
        top = int(torch.randint(0, height - h + 1, (), generator=generator))
        left = int(torch.randint(0, width - w + 1, (), generator=generator))
        region = image[:, top:top + h, left:left + w]
        if "r" in channels:
            region[:3] = torch.rand((3, 1, 1), generator=generator)
        if "depth" in channels:
            measured = region[-1][region[-1] > 0]
            nearest = float(measured.min()) if measured.numel() else 1.0
            region[-1] = _uniform(generator, 0.25, max(0.25, nearest - 0.02))
