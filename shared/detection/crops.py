"""Depth crops around 2D boxes: what the detector's second stage (shared/detection/classifier.py) reads.

CONVENTIONS
- Input: depth float32 (H, W) metres, 0 = no measurement; boxes float (K, 4) xyxy pixels of that image,
  x right, y down (shared/detection/metrics.py); ``fx_px`` the focal length along x, pixels.
- A box's crop is the square of side ``context * max(w, h)`` about the box centre (at least 4 px before
  the context), resampled to ``side_px`` x ``side_px`` by ``torchvision.ops.roi_align`` (bilinear, two
  samples per bin and axis, pixel centres at +0.5). Depth and the measured-depth mask are resampled
  together and depth divided by the mask's average, so missing pixels do not pull depth towards 0; a
  crop pixel is measured when more than half of what it averages is.
- Output float32 (K, 3, side_px, side_px), channels:
  0. depth minus the crop's reference depth, over ``depth_scale_m``, clipped to +-``depth_clip``; 0 where
     not measured. The reference is the median measured depth of the crop's central half (the lower middle
     value of an even count, as ``torch.nanmedian``; of the whole crop when the centre has none; 1 m when
     nothing is measured);
  1. 1 where depth is measured, else 0 (outside the image: 0);
  2. the crop's side in metres at the reference depth (``side_px_in_image * z_ref / fx_px``) over
     ``size_scale_m``, the same everywhere in the crop.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torchvision.ops import roi_align

from fsnet.shared.detection.config import CropClassifierConfig

#: Boxes smaller than this (pixels, longer side) are cropped as if they were this long.
MIN_BOX_SIDE_PX = 4.0
#: The reference depth of a crop with no measured pixel.
UNMEASURED_REFERENCE_M = 1.0


def square_crop_boxes(boxes_xyxy: torch.Tensor, context: float) -> torch.Tensor:
    """(K, 4) boxes -> (K, 4) the squares they are cropped to (see CONVENTIONS)."""
    centre = (boxes_xyxy[:, :2] + boxes_xyxy[:, 2:]) / 2
    half = (boxes_xyxy[:, 2:] - boxes_xyxy[:, :2]).amax(dim=1).clamp(min=MIN_BOX_SIDE_PX)[:, None] * context / 2
    return torch.cat([centre - half, centre + half], dim=1)


def depth_crops(depth_m: np.ndarray | torch.Tensor, boxes_xyxy: np.ndarray | torch.Tensor, fx_px: float,
                config: CropClassifierConfig) -> torch.Tensor:
    """The crops of ``boxes_xyxy`` in ``depth_m``: float32 (K, 3, side_px, side_px) (see CONVENTIONS)."""
    depth = torch.as_tensor(np.asarray(depth_m, dtype=np.float32))
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be (H, W), got {tuple(depth.shape)}")
    boxes = torch.as_tensor(np.asarray(boxes_xyxy, dtype=np.float32)).reshape(-1, 4)
    side = config.side_px
    if len(boxes) == 0:
        return torch.zeros((0, 3, side, side))
    squares = square_crop_boxes(boxes, config.context)
    # Only the part of the image the squares cover is read (one pixel of margin for the bilinear taps).
    x0, y0 = (int(max(0, math.floor(float(v)) - 1)) for v in squares[:, :2].amin(dim=0))
    x1, y1 = (int(math.ceil(float(v)) + 1) for v in squares[:, 2:].amax(dim=0))
    region = depth[y0:max(y0, y1), x0:max(x0, x1)]
    planes = torch.stack([region, (region > 0).float()])[None]
    offset = torch.tensor([x0, y0, x0, y0], dtype=squares.dtype)
    sampled = roi_align(planes, [squares - offset], output_size=side, spatial_scale=1.0, sampling_ratio=2,
                        aligned=True)
    measured = sampled[:, 1] > 0.5
    crop_depth = torch.where(measured, sampled[:, 0] / sampled[:, 1].clamp(min=1e-6), torch.nan)
    reference = _reference_depth(crop_depth)
    relative = ((crop_depth - reference[:, None, None]) / config.depth_scale_m).clamp(-config.depth_clip,
                                                                                    config.depth_clip)
    relative = torch.where(measured, relative, torch.zeros_like(relative))
    side_m = (squares[:, 2] - squares[:, 0]) * reference / fx_px
    size = (side_m / config.size_scale_m)[:, None, None].expand(-1, side, side)
    return torch.stack([relative, measured.float(), size], dim=1)


def _reference_depth(crop_depth: torch.Tensor) -> torch.Tensor:
    """(K, S, S) depth, NaN where not measured -> (K,) the median of the central half, else of the crop."""
    k, side = crop_depth.shape[0], crop_depth.shape[1]
    q = side // 4
    central = torch.nanmedian(crop_depth[:, q:side - q, q:side - q].reshape(k, -1), dim=1).values
    whole = torch.nanmedian(crop_depth.reshape(k, -1), dim=1).values
    return torch.nan_to_num(torch.where(torch.isnan(central), whole, central), nan=UNMEASURED_REFERENCE_M)
