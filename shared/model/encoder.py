"""The 3DGC encoder and the per-point features it hands to the heads.

The stack is the FS-Net / GPV-Pose one: surface conv -> conv (BN, ReLU) -> pool -> conv (BN, ReLU)
-> conv (BN, ReLU) -> pool -> conv (no BN, no ReLU); the global feature is the max over points of
the last map. The per-point feature of an original point is the concatenation of the five maps
(coarse ones copied from the nearest coarse point) and the category one-hot, e.g.
128 + 128 + 256 + 256 + 512 + 6 = 1286 channels in the paper preset.

The fast path never builds that concatenation: :func:`first_layer` evaluates a Linear layer on it
block by block, each block at its own resolution, and copies results instead of inputs. A coarse
block of N/16 points costs N/16 rows of matmul instead of N. The reference path concatenates.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import torch
import torch.nn as nn

from fsnet.shared.model.config import EncoderConfig
from fsnet.shared.model.gcn3d import GraphConv, Impl, PointHierarchy, SurfaceConv, pool_features
from fsnet.shared.model.gcn_ops import gather_points, gather_points_reference
from fsnet.shared.model.reductions import max_over


@dataclass
class PointFeatures:
    """Per-point features kept at their own resolutions.

    ``maps[m]`` is (B, N_r, C_m) at resolution ``resolution[m]``; ``up[r]`` (B, N) maps every original
    point to its nearest point of resolution r (``None`` for r = 0); ``onehot`` is (B, n_categories).
    """

    maps: list[torch.Tensor]
    resolution: list[int]
    up: list[torch.Tensor | None]
    onehot: torch.Tensor
    global_feature: torch.Tensor  # (B, C_last): max over all points of the last map

    @property
    def channels(self) -> int:
        """Width of the per-point feature: every map plus the one-hot."""
        return sum(m.shape[-1] for m in self.maps) + self.onehot.shape[-1]

    def rows(self, resolution: int, index: torch.Tensor | None) -> torch.Tensor | None:
        """(B, M) indices into resolution r for the original points ``index`` (B, M); ``None``: all, identity."""
        up = self.up[resolution]
        if up is None:
            return index
        return up if index is None else up.gather(1, index)

    def dense(self, index: torch.Tensor | None = None) -> torch.Tensor:
        """The concatenated per-point feature (B, M, channels) of original points ``index`` (or all): the
        reference path's input to a head."""
        parts = []
        for feature, res in zip(self.maps, self.resolution, strict=True):
            rows = self.rows(res, index)
            parts.append(feature if rows is None else gather_points_reference(feature, rows))
        M = parts[0].shape[1]
        parts.append(self.onehot[:, None, :].expand(-1, M, -1))
        return torch.cat(parts, dim=-1)

    @cached_property
    def blocks(self) -> list[tuple[int, torch.Tensor]]:
        """The maps in column order with adjacent ones at one resolution concatenated, once per forward:
        (resolution, (B, N_r, width)) pairs, what :func:`first_layer` multiplies block by block."""
        blocks = []
        m = 0
        while m < len(self.maps):
            res = self.resolution[m]
            group = [self.maps[m]]
            while m + len(group) < len(self.maps) and self.resolution[m + len(group)] == res:
                group.append(self.maps[m + len(group)])
            blocks.append((res, group[0] if len(group) == 1 else torch.cat(group, dim=-1)))
            m += len(group)
        return blocks

    def map_at(self, m: int, index: torch.Tensor | None) -> torch.Tensor:
        """Map ``m`` at original points ``index`` (B, M) -> (B, M, C_m)."""
        rows = self.rows(self.resolution[m], index)
        return self.maps[m] if rows is None else gather_points(self.maps[m], rows)


def first_layer(linear: nn.Linear, features: PointFeatures, index: torch.Tensor | None,
                extras: list[torch.Tensor], impl: Impl) -> torch.Tensor:
    """``linear`` applied to [per-point feature, *extras] at original points ``index`` (B, M), or all.

    Args:
        linear: in_features = features.channels + sum of the extras' widths, columns in that order.
        features: the encoder's output.
        index: (B, M) int64 original-point indices, or ``None`` for all N points.
        extras: per-sample vectors (B, C_e) appended to every point's input (e.g. a global feature).
    Returns:
        (B, M, out_features), before any activation.
    """
    if impl == "reference":
        x = features.dense(index)
        M = x.shape[1]
        x = torch.cat([x, *[e[:, None, :].expand(-1, M, -1) for e in extras]], dim=-1)
        return linear(x)
    weight = linear.weight  # (out, in)
    # Per-sample terms (one-hot, extras) are one small matmul, broadcast over the points.
    col = sum(m.shape[-1] for m in features.maps)
    per_sample = [features.onehot, *extras]
    flat = torch.cat(per_sample, dim=-1)
    out_sample = torch.addmm(linear.bias, flat, weight[:, col:col + flat.shape[-1]].t())  # (B, out)
    M = features.maps[0].shape[1] if index is None else index.shape[1]
    out = None
    start = 0
    for res, x in features.blocks:
        width = x.shape[-1]
        w = weight[:, start:start + width].t()
        rows = features.rows(res, index)
        if rows is not None and x.shape[1] < M:
            # Coarse: multiply the few coarse rows, then copy the results out.
            term = gather_points(x @ w, rows)
        else:
            term = (x if rows is None else gather_points(x, rows)) @ w
        # Every term is a new tensor that no backward reads: summed in place, without a pass per sum.
        out = term if out is None else out.add_(term)
        start += width
    return out.add_(out_sample[:, None, :])


class GCN3DEncoder(nn.Module):
    """Points (hierarchy) and one-hot (B, n_categories) -> :class:`PointFeatures`."""

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.config = config
        c1, c2, c3, c4 = config.channels
        s = config.supports
        self.surface = SurfaceConv(config.surface_channels, s)
        self.conv1 = GraphConv(config.surface_channels, c1, s)
        self.conv2 = GraphConv(c1, c2, s)
        self.conv3 = GraphConv(c2, c3, s)
        self.conv4 = GraphConv(c3, c4, s)
        self.bn1 = nn.BatchNorm1d(c1)
        self.bn2 = nn.BatchNorm1d(c2)
        self.bn3 = nn.BatchNorm1d(c3)

    @staticmethod
    def _bn_relu(bn: nn.BatchNorm1d, x: torch.Tensor) -> torch.Tensor:
        B, N, C = x.shape
        return bn(x.reshape(B * N, C)).relu_().view(B, N, C)

    def forward(self, hierarchy: PointHierarchy, onehot: torch.Tensor, impl: Impl) -> PointFeatures:
        l0, l1, l2 = hierarchy.levels
        be = hierarchy.backend
        p, with_self = self.config.pool_neighbours, self.config.pool_includes_self
        f0 = self.surface(l0, be, impl).relu_()
        f1 = self._bn_relu(self.bn1, self.conv1(l0, f0, be, impl))
        pooled1 = pool_features(f1, l0, hierarchy.kept[0], p, with_self, be, impl)
        f2 = self._bn_relu(self.bn2, self.conv2(l1, pooled1, be, impl))
        f3 = self._bn_relu(self.bn3, self.conv3(l1, f2, be, impl))
        pooled2 = pool_features(f3, l1, hierarchy.kept[1], p, with_self, be, impl)
        f4 = self.conv4(l2, pooled2, be, impl)
        return PointFeatures(maps=[f0, f1, f2, f3, f4], resolution=[0, 0, 1, 1, 2], up=hierarchy.up,
                             onehot=onehot, global_feature=max_over(f4, 1))


class PointNetEncoder(nn.Module):
    """A plain PointNet with the 3DGC encoder's widths: the ablation's "w/o 3DGC" (``EncoderConfig.kind``).

    Five per-point layers ``3 -> surface -> c1 -> c2 -> c3 -> c4`` (BN and ReLU on all but the last, like
    the 3DGC stack) on the centred points in length units; every map stays at full resolution, so the
    heads read the same five maps and the same channel count as with 3DGC.
    """

    def __init__(self, config: EncoderConfig, length_unit_m: float) -> None:
        super().__init__()
        self.config = config
        self.length_unit_m = length_unit_m
        widths = [3, config.surface_channels, *config.channels]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:], strict=True))
        self.norms = nn.ModuleList(nn.BatchNorm1d(b) for b in widths[1:-1])

    def forward(self, points: torch.Tensor, onehot: torch.Tensor) -> PointFeatures:
        """``points`` (B, N, 3) centred, metres; ``onehot`` (B, n_categories)."""
        B, N, _ = points.shape
        h = (points / self.length_unit_m).reshape(B * N, 3)
        maps = []
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i < len(self.norms):
                h = torch.relu(self.norms[i](h))
            maps.append(h.view(B, N, -1))
        return PointFeatures(maps=maps, resolution=[0] * len(maps), up=[None], onehot=onehot,
                             global_feature=max_over(maps[-1], 1))
