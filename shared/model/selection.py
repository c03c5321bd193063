"""Choosing the segmented object points the rotation, reconstruction and residual heads work on.

Heads need a fixed number M of points per sample. The points marked object (by the segmentation
head, or by the ground-truth mask during training) are put first in a random order and M of them are
taken, cycling through them when there are fewer than M. When fewer than ``min_points`` are marked,
the ``min_points`` points the segmentation head finds most object-like are used instead (the marked
ones first), so a sample is never empty; ``fallback`` reports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from fsnet.shared.model.ranking import stable_argsort


@dataclass
class ObjectSelection:
    """index (B, M) int64 into the input points; centre (B, 3): mean of the chosen set (the set, not the
    M resampled copies, so repeats do not bias it); count (B,) points marked object; fallback (B,) bool."""

    index: torch.Tensor
    centre: torch.Tensor
    count: torch.Tensor
    fallback: torch.Tensor


def select_object_points(points: torch.Tensor, object_mask: torch.Tensor, object_score: torch.Tensor,
                         num: int, min_points: int, draws: torch.Tensor) -> ObjectSelection:
    """Pick ``num`` object points per sample.

    Args:
        points: (B, N, 3) float.
        object_mask: (B, N) bool, the points marked object.
        object_score: (B, N) float, how object-like each point is (ranks the fallback set).
        num: M, points per sample returned.
        min_points: below this many marked points, fall back to the ``min_points`` best scored.
        draws: (B, N) in [0, 1): marked points are taken in order of decreasing draw (``Draws.select``).
    """
    N = points.shape[1]
    mask = object_mask.bool()
    count = mask.sum(dim=1)
    fallback = count < min_points
    # Marked points rank first (random order among them); unmarked ones follow by score, for the
    # fallback. Scores are squashed into (-1, 0) so they never outrank a marked point.
    score = -torch.sigmoid(-object_score.detach().to(points.dtype))
    key = torch.where(mask, 1.0 + draws.to(points.dtype), score)
    order = stable_argsort(key, descending=True)
    size = torch.where(fallback, torch.full_like(count, min(min_points, N)), count)  # (B,) >= 1
    positions = torch.arange(num, device=points.device)[None, :] % size[:, None]
    index = order.gather(1, positions)
    in_set = (torch.arange(N, device=points.device)[None, :] < size[:, None]).to(points.dtype)
    chosen = points.gather(1, order[..., None].expand(-1, -1, 3))
    centre = (chosen * in_set[..., None]).sum(dim=1) / size[:, None].to(points.dtype)
    return ObjectSelection(index=index, centre=centre, count=count, fallback=fallback)
