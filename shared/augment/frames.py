"""Batched camera <-> object frame changes of point clouds in torch (any device, any float dtype).

CONVENTIONS
- Poses are ``R_cam_from_obj`` (B, 3, 3) and ``t_cam_from_obj`` (B, 3), metres: ``p_cam = R p_obj + t``
  for column vectors; with points stored as rows (B, N, 3) that is ``p_cam = p_obj R^T + t``.
"""

from __future__ import annotations

import torch


def points_cam_to_obj(points_cam_m: torch.Tensor, rotation: torch.Tensor, translation_m: torch.Tensor
                      ) -> torch.Tensor:
    """Object-frame points ``R^T (p - t)``: (B, N, 3) from camera-frame (B, N, 3), R (B, 3, 3), t (B, 3)."""
    return (points_cam_m - translation_m[:, None, :]) @ rotation


def points_obj_to_cam(points_obj_m: torch.Tensor, rotation: torch.Tensor, translation_m: torch.Tensor
                      ) -> torch.Tensor:
    """Camera-frame points ``R p + t``: (B, N, 3) from object-frame (B, N, 3), R (B, 3, 3), t (B, 3)."""
    return points_obj_m @ rotation.transpose(-1, -2) + translation_m[:, None, :]
