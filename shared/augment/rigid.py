"""Small rigid perturbation of a whole crop (object and background) with the pose labels updated.

CONVENTIONS
- Camera frame OpenCV, metres; labels ``R_cam_from_obj``, ``t`` (docs/conventions.md). Points
  (B, N, 3) are rows, so ``R p`` is written ``p R^T``.
- A perturbation is ``(dR, dt)``: ``dR`` a rotation by ``angle ~ U(0, max_angle)`` about a uniformly
  random axis, ``dt_i ~ U(-max_shift_i, max_shift_i)`` per camera axis.
- Pivot ``camera``: ``p' = dR p + dt``, ``R' = dR R``, ``t' = dR t + dt``. Rotating about the
  camera centre keeps every viewing ray a viewing ray, so the crop is exactly what a rotated camera
  would see (self-occlusion stays consistent); the object also moves sideways by about z * angle.
- Pivot ``object``: ``p' = dR (p - t) + t + dt``, ``R' = dR R``, ``t' = t + dt`` (FS-Net's
  public scheme: the object stays in place but its visible side no longer faces the camera exactly).
- In both, ``R' p_obj + t'`` equals the perturbed point of every object point ``p = R p_obj + t``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch

from fsnet.shared.config import Config, bounded


@dataclass(frozen=True)
class RigidPerturbConfig(Config):
    """Rigid perturbation settings (defaults close to FS-Net's and GPV-Pose's).

    Attributes:
        probability: chance that an object's crop is perturbed.
        max_angle_deg: largest rotation angle, degrees.
        max_shift_m: largest shift along camera x, y, z, metres (FS-Net: 5, 5, 25 mm; GPV: 50 mm).
        pivot: ``camera`` or ``object``; see the module CONVENTIONS.
    """

    probability: float = bounded(1.0, ge=0, le=1)
    max_angle_deg: float = bounded(15.0, ge=0, le=180)
    max_shift_m: tuple[float, float, float] = bounded((0.02, 0.02, 0.05), ge=0)
    pivot: Literal["camera", "object"] = "camera"


def sample_rigid_perturbations(batch: int, config: RigidPerturbConfig, generator: torch.Generator,
                               dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """Random ``(dR (B, 3, 3), dt (B, 3) metres)`` on the generator's device; identity where not drawn."""
    device = generator.device
    axis = torch.randn(batch, 3, generator=generator, device=device, dtype=dtype)
    uniform = torch.rand(batch, 5, generator=generator, device=device, dtype=dtype)
    applied = (uniform[:, 4:5] < config.probability).to(dtype)
    angle = math.radians(config.max_angle_deg) * uniform[:, 0:1] * applied
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    # Python-scalar factors per column: no host-to-device copy on CUDA.
    shift = torch.stack([(2 * uniform[:, 1 + i] - 1) * config.max_shift_m[i] for i in range(3)], dim=-1)
    shift = shift * applied
    return axis_angle_to_matrix(axis * angle), shift


def apply_rigid_perturbation(points_cam_m: torch.Tensor, rotation: torch.Tensor, translation_m: torch.Tensor,
                             delta_rotation: torch.Tensor, delta_translation_m: torch.Tensor,
                             pivot: Literal["camera", "object"] = "camera"
                             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Move every point of each crop rigidly and update ``R``, ``t`` to match.

    Args:
        points_cam_m: (B, N, 3) camera-frame points, metres.
        rotation: (B, 3, 3) ``R_cam_from_obj``.
        translation_m: (B, 3) ``t_cam_from_obj``, metres.
        delta_rotation: (B, 3, 3) ``dR``.
        delta_translation_m: (B, 3) ``dt``, metres.
        pivot: rotate about the camera centre or about the object's box centre.
    Returns:
        ``(points_cam_m, rotation, translation_m)`` after the perturbation.
    """
    if pivot == "camera":
        centre = torch.zeros_like(translation_m)
    elif pivot == "object":
        centre = translation_m
    else:
        raise ValueError(f"pivot must be 'camera' or 'object', got {pivot!r}")
    points = (points_cam_m - centre[:, None]) @ delta_rotation.transpose(-1, -2) \
        + (centre + delta_translation_m)[:, None]
    new_translation = ((translation_m - centre)[:, None] @ delta_rotation.transpose(-1, -2))[:, 0] \
        + centre + delta_translation_m
    return points, delta_rotation @ rotation, new_translation


def axis_angle_to_matrix(axis_angle_rad: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: (B, 3) axis * angle (radians) -> (B, 3, 3) rotation matrices."""
    angle = axis_angle_rad.norm(dim=-1, keepdim=True)
    axis = axis_angle_rad / angle.clamp_min(1e-12)
    x, y, z = axis.unbind(-1)
    zero = torch.zeros_like(x)
    skew = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(-1, 3, 3)
    eye = torch.eye(3, dtype=axis_angle_rad.dtype, device=axis_angle_rad.device)
    sin, cos = torch.sin(angle)[..., None], torch.cos(angle)[..., None]
    return eye + sin * skew + (1 - cos) * (skew @ skew)
