"""3DGC layers (surface convolution, graph convolution, pooling) and the point hierarchy they run on.

CONVENTIONS
- Points ``(B, N, 3)`` float, any metric frame (the model passes camera-frame points minus their
  mean). Features ``(B, N, C)``, one row per point.
- A :class:`PointHierarchy` holds three resolutions: ``N``, ``N // rate`` and ``N // rate**2``
  points. Each coarser level is a random subset of the level above (one subset per sample, given by
  the pooling draws of shared/model/draws.py), and every original point knows its nearest point of each
  coarser level (``up``) so coarse features can be copied back to full resolution.
- Every layer takes ``impl``: ``fast`` (fused kernels, pool only the kept points) or ``reference``
  (the public gcn3d.py formulation, every neighbour tensor materialised). Both compute the same
  function of the same parameters.
- Parameters follow the public layout: support directions ``(3, S * C)``, graph-conv weight
  ``(C_in, (S + 1) * C)`` (centre channels first) and bias ``((S + 1) * C)``, uniform init.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn as nn
import torch.nn.functional as F

from fsnet.shared.model.gcn_ops import (
    Backend,
    gather_points,
    gather_points_reference,
    gcn_aggregate,
    gcn_aggregate_reference,
    knn_indices,
    neighbour_directions,
)
from fsnet.shared.model.ranking import stable_argsort
from fsnet.shared.model.reductions import max_over

Impl = Literal["fast", "reference"]


@dataclass
class GraphLevel:
    """One resolution: points (B, N_l, 3), neighbours (B, N_l, k_l) int64, unit directions (B, N_l, k_l, 3)."""

    points: torch.Tensor
    nbr: torch.Tensor
    dirs: torch.Tensor


@dataclass
class PointHierarchy:
    """Three levels plus the maps between them.

    ``kept[l]`` (B, N_{l+1}) indexes level l's points kept in level l+1; ``up[l]`` (B, N_0) indexes,
    for every original point, its nearest point of level l (``up[0]`` is ``None``: the identity).
    """

    levels: list[GraphLevel]
    kept: list[torch.Tensor]
    up: list[torch.Tensor | None]
    backend: Backend

    @property
    def num_points(self) -> int:
        return self.levels[0].points.shape[1]


def level_neighbours(num_points: int, k: int, level: int) -> int:
    """k at a level: the configured k at full resolution, then ``min(k, N_l // 8)`` (the public rule)."""
    return k if level == 0 else max(1, min(k, num_points // 8))


def build_hierarchy(points: torch.Tensor, neighbours: int, pool_rate: int, backend: Backend,
                    pool_draws: Sequence[torch.Tensor]) -> PointHierarchy:
    """Neighbour graphs of three resolutions, random pooling subsets and the upsampling maps.

    Args:
        points: (B, N, 3) float.
        neighbours: k at full resolution.
        pool_rate: each pooling keeps ``N_l // pool_rate`` points.
        backend: kernel backend for the neighbour search.
        pool_draws: (B, N_l) per pooling: each keeps its points of smallest draw (``Draws.pool``,
            shared/model/draws.py).
    """
    levels: list[GraphLevel] = []
    kept: list[torch.Tensor] = []
    up: list[torch.Tensor | None] = [None]
    current = points
    for level in range(3):
        n = current.shape[1]
        k = level_neighbours(n, neighbours, level)
        nbr = knn_indices(current, current, k, exclude_self=True, backend=backend)
        levels.append(GraphLevel(current, nbr, neighbour_directions(current, nbr)))
        if level == 2:
            break
        keep = n // pool_rate
        index = stable_argsort(pool_draws[level])[:, :keep]
        kept.append(index)
        current = gather_points(current, index)
        up.append(knn_indices(points, current, 1, exclude_self=False, backend=backend)[..., 0])
    return PointHierarchy(levels, kept, up, backend)


class SurfaceConv(nn.Module):
    """3DGC on coordinates only: ``out[i, c] = sum_s max_j relu(cos(d_ij, u_sc))``; (B, N, C), values >= 0."""

    def __init__(self, channels: int, supports: int) -> None:
        super().__init__()
        self.channels = channels
        self.directions = nn.Parameter(torch.empty(3, supports * channels))
        bound = 1.0 / math.sqrt(supports * channels)
        nn.init.uniform_(self.directions, -bound, bound)

    def forward(self, level: GraphLevel, backend: Backend, impl: Impl) -> torch.Tensor:
        support = F.normalize(self.directions, dim=0)
        if impl == "reference":
            return gcn_aggregate_reference(level.dirs, level.nbr, support, None, self.channels)
        return gcn_aggregate(level.dirs, level.nbr, support, None, self.channels, backend)


class GraphConv(nn.Module):
    """3DGC on features: centre term plus ``sum_s max_j relu(cos(d_ij, u_sc)) * (W_s f_j + b_s)``.

    Input (B, N, C_in) -> output (B, N, C_out).
    """

    def __init__(self, in_channels: int, out_channels: int, supports: int) -> None:
        super().__init__()
        self.out_channels = out_channels
        self.weight = nn.Parameter(torch.empty(in_channels, (supports + 1) * out_channels))
        self.bias = nn.Parameter(torch.empty((supports + 1) * out_channels))
        self.directions = nn.Parameter(torch.empty(3, supports * out_channels))
        bound = 1.0 / math.sqrt(out_channels * (supports + 1))
        for p in (self.weight, self.bias, self.directions):
            nn.init.uniform_(p, -bound, bound)

    def forward(self, level: GraphLevel, features: torch.Tensor, backend: Backend, impl: Impl) -> torch.Tensor:
        B, N, C = features.shape
        linear_out = torch.addmm(self.bias, features.reshape(B * N, C), self.weight).view(B, N, -1)
        support = F.normalize(self.directions, dim=0)
        if impl == "reference":
            return gcn_aggregate_reference(level.dirs, level.nbr, support, linear_out, self.out_channels)
        return gcn_aggregate(level.dirs, level.nbr, support, linear_out, self.out_channels, backend)


def pool_features(features: torch.Tensor, level: GraphLevel, kept: torch.Tensor, pool_neighbours: int,
                  include_self: bool, backend: Backend, impl: Impl) -> torch.Tensor:
    """3DGC pooling: each kept point takes the channel-wise max over its nearest points.

    The public code (gcn3d.py ``Pool_layer``) maxes over the ``pool_neighbours`` nearest points
    *other than* the point itself, searched afresh at every pooling; ``include_self`` adds the point
    (the rule the shipped default model was trained with, ``EncoderConfig.pool_includes_self``).

    Args:
        features: (B, N_l, C) at level l.
        level: level l (its neighbour lists, nearest first).
        kept: (B, N_{l+1}) the points of level l kept.
        pool_neighbours: neighbours in the max besides the point itself.
        include_self: also max over the point itself.
        backend: kernel backend, for a level whose graph has fewer than ``pool_neighbours`` neighbours.
    Returns:
        (B, N_{l+1}, C).
    """
    B, N, _ = features.shape
    nbr = level.nbr
    if nbr.shape[-1] < pool_neighbours:
        # A coarse level's graph keeps min(k, N_l // 8) neighbours; pooling still searches its own.
        nbr = knn_indices(level.points, level.points, min(pool_neighbours, N - 1), exclude_self=True,
                          backend=backend)
    window = nbr[..., :pool_neighbours]
    if include_self:
        self_index = torch.arange(N, device=features.device).view(1, N, 1).expand(B, N, 1)
        window = torch.cat([self_index, window], dim=-1)  # (B, N, P + 1)
    if impl == "reference":
        # The public formulation: pool every point, then keep a subset.
        pooled = gather_points_reference(features, window).max(dim=2).values
        return gather_points_reference(pooled, kept)
    window = window.gather(1, kept.unsqueeze(-1).expand(-1, -1, window.shape[-1]))
    return max_over(gather_points(features, window), 2)
