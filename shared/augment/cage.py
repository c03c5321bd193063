"""The box-cage 3D deformation of the paper's section 3.5, batched in torch, with exact labels.

The cage is the object's tight box. Its faces move along their normals (enlarging, shrinking, or
moving one face), its middle plane along each axis moves (the two halves stretch differently), and
an end face along Y may shrink in area (a taper). Object points move with the cage; background
points stay. The paper's form: ``P' = R F(R^T (P - T)) + T``.

CONVENTIONS
- Camera frame OpenCV, metres; ``R_cam_from_obj``, ``t`` the box centre; ``size_m`` extents
  (docs/conventions.md). Points (B, N, 3), labels ``seg`` (B, N) with 1 = object.
- A deformation is stated in units of the original extents ``s``, relative to the original box
  centre: per axis the new low face ``a``, middle plane ``m`` and high face ``b`` (identity
  ``-1/2, 0, 1/2``), and the width factors ``g_bottom, g_top`` of the -Y and +Y faces (identity 1).
- The map ``F`` of an object-frame point ``p`` with ``u = p / s`` (per axis):
  ``q = s (m + 2u (m - a))`` for ``u < 0`` and ``q = s (m + 2u (b - m))`` otherwise, then with
  ``h = clamp((q_y - s_y a_y) / (s_y (b_y - a_y)), 0, 1)``, ``g = g_bottom + (g_top - g_bottom) h``,
  ``c = s (a + b) / 2``: ``q_x <- c_x + g (q_x - c_x)``, same for z.
- Labels, exact by construction: ``size' = s (b - a)``, ``t' = t + R c``, ``R' = R``. The
  per-axis maps are increasing, so the extreme points of ANY object stay extreme and its tight
  box ``[-s/2, s/2]`` maps onto ``[s a, s b]``. A taper only narrows one end, so the box is kept
  when the object's widest section lies at the other end (the rules allow it only then).
- Randomness: one ``torch.rand`` of a fixed shape per call, so a seed fixes the result on a device.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import torch

from fsnet.shared.augment.cage_rules import DEFAULT_CAGE_RULES, CageRule, CageRuleTables, missing_rules, rule_tables
from fsnet.shared.augment.frames import points_cam_to_obj, points_obj_to_cam
from fsnet.shared.config import Config, bounded

_N_DRAWS = 15  # 3 scales, 6 face moves, 3 mid-plane moves, taper end and factor, apply


@dataclass(frozen=True)
class DeformConfig(Config):
    """Box-cage deformation settings.

    Attributes:
        probability: chance that an object is deformed (the others keep the identity cage).
        rules: per-category ranges; every registered category needs one.
    """

    probability: float = bounded(0.8, ge=0, le=1)
    rules: Mapping[str, CageRule] = field(default_factory=lambda: DEFAULT_CAGE_RULES)

    def __post_init__(self) -> None:
        super().__post_init__()
        missing = missing_rules(self.rules)
        if missing:
            raise ValueError(f"DeformConfig.rules lack categories {missing}")


@dataclass(frozen=True)
class CageDeformation:
    """New cages of B objects, in units of their original extents (see the module CONVENTIONS).

    Attributes:
        low: (B, 3) new low faces ``a`` (identity -0.5).
        mid: (B, 3) new middle planes ``m`` (identity 0).
        high: (B, 3) new high faces ``b`` (identity 0.5).
        taper: (B, 2) width factors ``(g_bottom, g_top)`` of the -Y and +Y faces (identity 1).
    """

    low: torch.Tensor
    mid: torch.Tensor
    high: torch.Tensor
    taper: torch.Tensor

    @staticmethod
    def identity(batch: int, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
                 ) -> CageDeformation:
        """The deformation that changes nothing, for ``batch`` objects."""
        ones = torch.ones(batch, 3, device=device, dtype=dtype)
        return CageDeformation(low=-0.5 * ones, mid=0.0 * ones, high=0.5 * ones, taper=ones[:, :2].clone())


def sample_cage_deformations(category: torch.Tensor, config: DeformConfig, generator: torch.Generator,
                             dtype: torch.dtype = torch.float32, tables: CageRuleTables | None = None
                             ) -> CageDeformation:
    """Random cages for objects of the given categories, within their rules.

    Args:
        category: (B,) int64 category indices, on the device of ``generator``.
        config: probability and rules.
        generator: torch generator on the same device.
        dtype: float dtype of the result.
        tables: ``rule_tables(config.rules, ...)`` when the caller caches them on the device.
    """
    device = category.device
    rules = tables if tables is not None else rule_tables(config.rules, device, dtype)
    draws = torch.rand(category.shape[0], _N_DRAWS, generator=generator, device=device, dtype=dtype)
    scale_low, scale_high = rules.scale_low[category], rules.scale_high[category]
    scale = scale_low + (scale_high - scale_low) * draws[:, 0:3]
    scale = torch.where(rules.tie_xz[category, None] & (torch.arange(3, device=device) == 2),
                        scale[:, 0:1], scale)
    face = (2 * draws[:, 3:9] - 1) * rules.face_move[category]
    low = -0.5 * scale - face[:, 0::2]
    high = 0.5 * scale + face[:, 1::2]
    mid_fraction = 0.5 + (2 * draws[:, 9:12] - 1) * rules.mid_plane_move[category]
    mid = low + mid_fraction * (high - low)
    taper = _sample_taper(rules.taper_ends[category], rules.taper_min[category], draws[:, 12], draws[:, 13])
    deformed = draws[:, 14] < config.probability
    identity = CageDeformation.identity(category.shape[0], device, dtype)
    return CageDeformation(low=torch.where(deformed[:, None], low, identity.low),
                           mid=torch.where(deformed[:, None], mid, identity.mid),
                           high=torch.where(deformed[:, None], high, identity.high),
                           taper=torch.where(deformed[:, None], taper, identity.taper))


def _sample_taper(ends: torch.Tensor, taper_min: torch.Tensor, choice: torch.Tensor, amount: torch.Tensor
                  ) -> torch.Tensor:
    """(B, 2) end-face width factors: one allowed end shrunk by U(taper_min, 1), the other 1."""
    # Pick the bottom when only it is allowed, or when both are and the coin says so.
    bottom = ends[:, 0] & (~ends[:, 1] | (choice < 0.5))
    top = ends[:, 1] & ~bottom
    factor = taper_min + (1 - taper_min) * amount
    one = torch.ones_like(factor)
    return torch.stack([torch.where(bottom, factor, one), torch.where(top, factor, one)], dim=-1)


def apply_cage_deformation(points_cam_m: torch.Tensor, seg: torch.Tensor, rotation: torch.Tensor,
                           translation_m: torch.Tensor, size_m: torch.Tensor, deformation: CageDeformation
                           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Deform the object points of a batch and update the labels exactly.

    Args:
        points_cam_m: (B, N, 3) camera-frame points, metres.
        seg: (B, N) labels; only points with label 1 move.
        rotation: (B, 3, 3) ``R_cam_from_obj`` (unchanged by the deformation).
        translation_m: (B, 3) box centres, camera frame, metres.
        size_m: (B, 3) box extents, metres.
        deformation: the new cages.
    Returns:
        ``(points_cam_m, translation_m, size_m)`` after the deformation, same shapes.
    """
    low_m = deformation.low * size_m
    high_m = deformation.high * size_m
    centre_m = 0.5 * (low_m + high_m)
    new_size_m = high_m - low_m
    q = _piecewise_linear(points_cam_to_obj(points_cam_m, rotation, translation_m) / size_m[:, None],
                          deformation) * size_m[:, None]
    height = ((q[..., 1] - low_m[:, None, 1]) / new_size_m[:, None, 1]).clamp(0.0, 1.0)
    bottom, top = deformation.taper[:, None, 0], deformation.taper[:, None, 1]
    width = (bottom + (top - bottom) * height)[..., None]
    centre = centre_m[:, None, :]
    tapered = centre + width * (q - centre)  # only its x and z are used
    q = torch.stack([tapered[..., 0], q[..., 1], tapered[..., 2]], dim=-1)
    # q is relative to the old box centre, so R q + t lands in the camera frame directly.
    moved = points_obj_to_cam(q, rotation, translation_m)
    points = torch.where((seg == 1)[..., None], moved, points_cam_m)
    new_translation_m = translation_m + (rotation @ centre_m[..., None])[..., 0]
    return points, new_translation_m, new_size_m


def _piecewise_linear(u: torch.Tensor, deformation: CageDeformation) -> torch.Tensor:
    """The per-axis map of extent units: [-1/2, 0] -> [a, m] and [0, 1/2] -> [m, b], extended linearly."""
    low, mid, high = (x[:, None, :] for x in (deformation.low, deformation.mid, deformation.high))
    return mid + 2 * u * torch.where(u < 0, mid - low, high - mid)
