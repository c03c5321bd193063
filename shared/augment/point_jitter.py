"""Gaussian point jitter: independent noise on every coordinate of every point (camera frame, metres).

``p' = p + clamp(sigma_m * n, -clip_m, clip_m)``, ``n ~ N(0, I)``. Labels are unchanged: they describe
the object, the jitter its measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from fsnet.shared.config import Config, bounded


@dataclass(frozen=True)
class PointJitterConfig(Config):
    """Point jitter settings.

    Attributes:
        sigma_m: standard deviation per coordinate, metres (0 turns the jitter off).
        clip_m: largest displacement per coordinate, metres (bounds the tail).
    """

    sigma_m: float = bounded(0.001, ge=0)
    clip_m: float = bounded(0.003, ge=0)


def jitter_points(points_cam_m: torch.Tensor, config: PointJitterConfig, generator: torch.Generator
                  ) -> torch.Tensor:
    """(B, N, 3) points plus clipped Gaussian noise drawn from ``generator`` (on the points' device)."""
    noise = torch.randn(points_cam_m.shape, generator=generator, device=points_cam_m.device,
                        dtype=points_cam_m.dtype)
    return points_cam_m + (config.sigma_m * noise).clamp(-config.clip_m, config.clip_m)
