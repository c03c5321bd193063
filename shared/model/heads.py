"""Heads on the encoder's features: segmentation, reconstruction, rotation decoders, residual PointNet.

CONVENTIONS
- Per-point layers are 1x1 convolutions written as ``nn.Linear`` on ``(B, M, C)``; BatchNorm runs on
  the flattened ``(B * M, C)`` (the same statistics as Conv1d + BatchNorm1d over ``(B, C, M)``).
- Heads that read per-point features get them through :func:`fsnet.shared.model.encoder.first_layer`, so
  the fast path never materialises the concatenated feature.
- Lengths the heads predict are in ``LossConfig.length_unit_m`` (the model converts to metres).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn

from fsnet.shared.model.encoder import PointFeatures, first_layer
from fsnet.shared.model.gcn3d import Impl
from fsnet.shared.model.reductions import max_over


def _mlp(widths: Sequence[int], batch_norm: bool, norm_last: bool, relu_last: bool) -> nn.ModuleList:
    """Linear layers between consecutive widths, each followed by (BN and) ReLU; the last as asked."""
    layers = nn.ModuleList()
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        last = i == len(widths) - 2
        if batch_norm and (norm_last or not last):
            layers.append(nn.BatchNorm1d(b))
        if relu_last or not last:
            layers.append(nn.ReLU(inplace=True))  # on a Linear's or a BatchNorm's output, which no backward reads
    return layers


def _apply_pointwise(layers: nn.ModuleList, x: torch.Tensor) -> torch.Tensor:
    """Run Linear / BatchNorm1d / ReLU layers on (B, M, C) points."""
    B, M, _ = x.shape
    y = x.reshape(B * M, -1)
    for layer in layers:
        y = layer(y)
    return y.view(B, M, -1)


class PointMLP(nn.Module):
    """Per-point MLP whose input is the encoder's per-point feature plus per-sample extras.

    ``widths`` are the output widths of its layers; every layer but the last has (BN,) ReLU; the last
    has them when ``activate_last``. (B, M, widths[-1]).
    """

    def __init__(self, in_channels: int, widths: Sequence[int], batch_norm: bool, activate_last: bool) -> None:
        super().__init__()
        self.first = nn.Linear(in_channels, widths[0])
        single = len(widths) == 1
        self.first_bn = nn.BatchNorm1d(widths[0]) if batch_norm and (activate_last or not single) else None
        self.first_relu = activate_last or not single
        self.rest = _mlp(widths, batch_norm, norm_last=activate_last, relu_last=activate_last)

    def forward(self, features: PointFeatures, index: torch.Tensor | None, extras: list[torch.Tensor],
                impl: Impl) -> torch.Tensor:
        h = first_layer(self.first, features, index, extras, impl)
        B, M, C = h.shape
        if self.first_bn is not None:
            h = self.first_bn(h.reshape(B * M, C)).view(B, M, C)
        if self.first_relu:
            h = h.relu_()
        return _apply_pointwise(self.rest, h)


class SegmentationHead(nn.Module):
    """Object vs background logits (B, N, 2) from per-point features and the global feature (FS-Net, no BN)."""

    def __init__(self, point_channels: int, global_channels: int, channels: Sequence[int]) -> None:
        super().__init__()
        self.mlp = PointMLP(point_channels + global_channels, [*channels, 2], batch_norm=False, activate_last=False)

    def forward(self, features: PointFeatures, impl: Impl) -> torch.Tensor:
        return self.mlp(features, None, [features.global_feature], impl)


class ReconstructionHead(nn.Module):
    """Observed-point reconstruction (B, M, 3), object-centred, in length units, from object points only.

    Each selected object point regresses its own position relative to the object centre, from its
    features and the max of the last map over the selected points (the object's global feature).
    """

    def __init__(self, point_channels: int, global_channels: int, channels: Sequence[int]) -> None:
        super().__init__()
        self.mlp = PointMLP(point_channels + global_channels, [*channels, 3], batch_norm=False, activate_last=False)

    def forward(self, features: PointFeatures, index: torch.Tensor, object_global: torch.Tensor,
                impl: Impl) -> torch.Tensor:
        return self.mlp(features, index, [object_global], impl)


class VectorDecoder(nn.Module):
    """One rotation decoder: per point (BN, ReLU) layers -> max over points -> MLP -> (B, out_channels)."""

    def __init__(self, point_channels: int, point_widths: Sequence[int], global_widths: Sequence[int],
                 out_channels: int, dropout: float) -> None:
        super().__init__()
        self.points = PointMLP(point_channels, point_widths, batch_norm=True, activate_last=True)
        self.global_mlp = _mlp([point_widths[-1], *global_widths], batch_norm=False, norm_last=False,
                               relu_last=True)
        self.dropout = nn.Dropout(dropout)
        self.out = nn.Linear(global_widths[-1] if global_widths else point_widths[-1], out_channels)

    def forward(self, features: PointFeatures, index: torch.Tensor, impl: Impl) -> torch.Tensor:
        g = max_over(self.points(features, index, [], impl), 1)
        for layer in self.global_mlp:
            g = layer(g)
        return self.out(self.dropout(g))


class RotationHead(nn.Module):
    """One decoder per representation group (decoupled) or one for all (joint): raw (B, D)."""

    def __init__(self, point_channels: int, point_widths: Sequence[int], global_widths: Sequence[int],
                 groups: Sequence[int], dropout: float) -> None:
        super().__init__()
        self.decoders = nn.ModuleList(VectorDecoder(point_channels, point_widths, global_widths, g, dropout)
                                      for g in groups)

    def forward(self, features: PointFeatures, index: torch.Tensor, impl: Impl) -> torch.Tensor:
        return torch.cat([d(features, index, impl) for d in self.decoders], dim=-1)


class ResidualPointNet(nn.Module):
    """Tiny PointNet on the segmented points (centred, length units) and the one-hot -> (B, 6).

    Outputs: translation residual (object centre minus the segmented points' mean) and size
    residual (size minus the category mean size), both in length units.
    """

    def __init__(self, point_widths: Sequence[int], global_widths: Sequence[int], n_categories: int,
                 dropout: float) -> None:
        super().__init__()
        # No ReLU on the last per-point layer before the max (FS-Net): signed features survive the pool.
        self.points = _mlp([3, *point_widths], batch_norm=True, norm_last=True, relu_last=False)
        self.global_mlp = _mlp([point_widths[-1] + n_categories, *global_widths], batch_norm=False,
                               norm_last=False, relu_last=True)
        self.dropout = nn.Dropout(dropout)
        self.out = nn.Linear(global_widths[-1], 6)

    def forward(self, points: torch.Tensor, onehot: torch.Tensor) -> torch.Tensor:
        h = _apply_pointwise(self.points, points)
        g = torch.cat([max_over(h, 1), onehot], dim=-1)
        for layer in self.global_mlp:
            g = layer(g)
        return self.out(self.dropout(g))
