"""2D box jitter: the gap between ground-truth boxes (training) and detections (inference).

CONVENTIONS
- Boxes are ``bbox_xyxy = (x1, y1, x2, y2)`` in pixels (docs/conventions.md), width ``w = x2 - x1``,
  height ``h = y2 - y1``, centre ``((x1 + x2) / 2, (y1 + y2) / 2)``.
- Jitter (FS-Net's public scheme): the centre moves by ``(du, dv) = (a_u w, a_v h)`` with
  ``a ~ U(-shift_fraction, shift_fraction)`` per axis, and each side is scaled independently,
  ``w' = s_u w``, ``h' = s_v h`` with ``s ~ U(scale_range)``. The jittered box may extend past the
  image; cropping clips it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsnet.shared.config import Config, bounded


@dataclass(frozen=True)
class BoxJitterConfig(Config):
    """Random shift and scale of a ground-truth 2D box (defaults: FS-Net's public code).

    Attributes:
        shift_fraction: largest centre shift, as a fraction of the box width (u) and height (v).
        scale_range: (low, high) of the independent width and height scale factors.
    """

    shift_fraction: float = bounded(0.1, ge=0, lt=0.5)
    scale_range: tuple[float, float] = bounded((0.9, 1.2), gt=0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.scale_range[0] > self.scale_range[1]:
            raise ValueError(f"BoxJitterConfig.scale_range must have low <= high, got {self.scale_range}")


def jitter_bbox(bbox_xyxy: tuple[float, float, float, float], config: BoxJitterConfig,
                rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A randomly shifted and scaled copy of ``bbox_xyxy`` (pixels); always four draws from ``rng``."""
    x1, y1, x2, y2 = (float(c) for c in bbox_xyxy)
    if not (x2 > x1 and y2 > y1):
        raise ValueError(f"bbox_xyxy must have x2 > x1 and y2 > y1, got {bbox_xyxy!r}")
    width, height = x2 - x1, y2 - y1
    shift_u, shift_v = rng.uniform(-config.shift_fraction, config.shift_fraction, size=2)
    scale_u, scale_v = rng.uniform(*config.scale_range, size=2)
    centre_u = 0.5 * (x1 + x2) + shift_u * width
    centre_v = 0.5 * (y1 + y2) + shift_v * height
    half_w, half_h = 0.5 * scale_u * width, 0.5 * scale_v * height
    return centre_u - half_w, centre_v - half_h, centre_u + half_w, centre_v + half_h
