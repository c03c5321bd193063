"""Test-time averaging: one object's pose as the mean of its poses under K seeded draws (shared/model/draws.py).

CONVENTIONS
- Inputs are object-major: rows ``b * K .. b * K + K - 1`` are object b's K draws (``repeat_interleave``).
- ``rotation`` (B*K, 3, 3) ``R_cam_from_obj``; the mean is the chordal L2 mean, the rotation nearest (in the
  Frobenius norm) to the average of the K matrices: the SVD projection of their sum. It needs no care about
  the representation (quaternion signs, FVR vectors) and is the maximum-likelihood mean for small spreads.
- ``translation_m`` and ``size_m`` (B*K, 3) average arithmetically.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from fsnet.shared.model.draws import Draws, averaging_draws


@dataclass(frozen=True)
class AveragedPose:
    """B objects' poses: ``rotation`` (B, 3, 3), ``translation_m`` (B, 3), ``size_m`` (B, 3)."""

    rotation: torch.Tensor
    translation_m: torch.Tensor
    size_m: torch.Tensor


def mean_rotation(rotations: torch.Tensor) -> torch.Tensor:
    """(B, K, 3, 3) rotations -> (B, 3, 3): the rotation nearest to their arithmetic mean."""
    u, _, vh = torch.linalg.svd(rotations.sum(dim=1))
    det = torch.linalg.det(u @ vh)
    flip = torch.ones_like(u[..., 0])
    flip[:, 2] = torch.where(det < 0, -1.0, 1.0).to(flip.dtype)
    return u @ torch.diag_embed(flip) @ vh


def average_draws(rotation: torch.Tensor, translation_m: torch.Tensor, size_m: torch.Tensor,
                  draws_per_object: int) -> AveragedPose:
    """The per-object means of object-major rows (see the module CONVENTIONS)."""
    k = draws_per_object
    b = rotation.shape[0] // k
    return AveragedPose(rotation=mean_rotation(rotation.reshape(b, k, 3, 3)),
                        translation_m=translation_m.reshape(b, k, 3).mean(dim=1),
                        size_m=size_m.reshape(b, k, 3).mean(dim=1))


def estimate_averaged(forward: Callable[[torch.Tensor, torch.Tensor, Draws], Any], points: torch.Tensor,
                      category: torch.Tensor, draws_per_object: int, eval_seed: int, pool_rate: int) -> AveragedPose:
    """Poses of B objects, each the mean of its poses under ``draws_per_object`` seeded draws (seeds
    ``eval_seed`` onwards, so K = 1 is the plain eval-mode forward), run as one batch of B * K.

    Args:
        forward: (points, category, draws) -> anything with ``rotation``, ``translation_m`` and ``size_m``
            (an eager :class:`~fsnet.shared.model.fsnet.FSNet`, or an exported model's runner).
        points: (B, N, 3); category: (B,) int64.
    Returns:
        (B, 3, 3), (B, 3), (B, 3).
    """
    k = draws_per_object
    B, N, _ = points.shape
    draws = averaging_draws(B, k, eval_seed, N, pool_rate, points.device)
    if k == 1:
        out = forward(points, category, draws)
        return AveragedPose(out.rotation, out.translation_m, out.size_m)
    out = forward(points.repeat_interleave(k, dim=0), category.repeat_interleave(k, dim=0), draws)
    return average_draws(out.rotation, out.translation_m, out.size_m, k)
