"""FS-Net: 3DGC autoencoder, rotation decoders and residual PointNet in one module.

CONVENTIONS
- Input ``points`` (B, N, 3) float32, metres, camera frame, not centred (the object crop, object
  plus background); ``category`` (B,) int64 index into ``config.categories``.
- Output poses are R_cam_from_obj ``rotation`` (B, 3, 3), ``translation_m`` (B, 3) camera frame
  (the object box centre), ``size_m`` (B, 3) the tight box extents along object X, Y, Z.
- The network subtracts the mean of the input points first (numerics only: 3DGC sees unit
  directions and neighbour graphs, so its features do not depend on a shift or uniform scale).
- A forward pass is two stages: :meth:`FSNet.network`, a function of the points, the categories and the
  draws (shared/model/draws.py) that returns raw tensors (:class:`NetworkOutput`: what an exported graph
  computes, shared/export/), and :func:`decode_outputs`, the post-processing (the rotation decoded from
  its representation, by Procrustes for FVR; residuals to metres), which ONNX has no operator for (SVD).
- The observed-point reconstruction is an auxiliary task: its head shapes the encoder's features through
  the loss and nothing downstream reads it, so it is computed only when asked (``reconstruct``; by default
  in training mode). Eval, serving and exported graphs skip it (0.57 of the ``paper`` object's 4.3 GFLOP).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from fsnet.shared.model.averaging import AveragedPose, estimate_averaged
from fsnet.shared.model.config import FSNetConfig
from fsnet.shared.model.draws import Draws, averaging_draws, random_draws
from fsnet.shared.model.encoder import GCN3DEncoder, PointNetEncoder
from fsnet.shared.model.gcn3d import Impl, build_hierarchy
from fsnet.shared.model.gcn_ops import Backend, default_backend, gather_points
from fsnet.shared.model.heads import ReconstructionHead, ResidualPointNet, RotationHead, SegmentationHead
from fsnet.shared.model.losses import LossTerms, fsnet_loss
from fsnet.shared.model.reductions import max_over
from fsnet.shared.model.representations import RotationRepresentation, make_representation
from fsnet.shared.model.selection import select_object_points


@dataclass
class NetworkOutput:
    """The network's raw outputs for B objects (N input points, M head points, D raw rotation dims).

    Field order is the order of an exported graph's outputs (shared/export/).
    """

    seg_logits: torch.Tensor  # (B, N, 2) background / object
    object_index: torch.Tensor  # (B, M) int64: the input points the heads used
    object_count: torch.Tensor  # (B,) int64: points marked object (mask used for the heads)
    fallback: torch.Tensor  # (B,) bool: too few marked, the most object-like points were used
    centre_m: torch.Tensor  # (B, 3) camera frame: mean of the segmented points
    reconstruction: torch.Tensor | None  # (B, M, 3) metres, camera axes, relative to the object centre; None
    # where not asked for (see CONVENTIONS)
    rotation_raw: torch.Tensor  # (B, D) the representation's raw prediction
    translation_residual: torch.Tensor  # (B, 3) length units: translation minus centre_m
    size_residual: torch.Tensor  # (B, 3) length units: size minus the category mean size


@dataclass
class FSNetOutput(NetworkOutput):
    """Everything the model predicts for a batch: the raw outputs and the poses decoded from them."""

    rotation: torch.Tensor  # (B, 3, 3) proper, R_cam_from_obj
    translation_m: torch.Tensor  # (B, 3) camera frame
    size_m: torch.Tensor  # (B, 3) metres, >= 1 mm
    green_vector: torch.Tensor | None  # (B, 3) camera frame, FVR / R6D: end minus start (length ~ L_g)
    red_vector: torch.Tensor | None  # (B, 3) camera frame, FVR / R6D (length ~ L_r)


class FSNet(nn.Module):
    """The network a :class:`FSNetConfig` describes. ``impl='reference'``: the eager baseline, same weights."""

    def __init__(self, config: FSNetConfig, impl: Impl = "fast") -> None:
        super().__init__()
        self.config = config
        self.impl: Impl = impl
        n_cat = len(config.categories)
        self.representation = config_representation(config)
        self.register_buffer("mean_size_m", torch.tensor(config.mean_size_m, dtype=torch.float32), persistent=False)
        enc = config.encoder
        self.encoder = (PointNetEncoder(enc, config.loss.length_unit_m) if enc.kind == "pointnet"
                        else GCN3DEncoder(enc))
        point_channels = enc.surface_channels + sum(enc.channels[:3]) + enc.channels[3] + n_cat
        global_channels = enc.channels[3]
        h = config.heads
        self.segmentation_head = SegmentationHead(point_channels, global_channels, h.seg_channels)
        self.reconstruction_head = ReconstructionHead(point_channels, global_channels, h.rec_channels)
        self.rotation_head = RotationHead(point_channels, h.rot_point_channels, h.rot_global_channels,
                                     self.representation.groups, h.dropout)
        # heads.residual=False (ablation): no residual network, t = centre of the segmented points, s = mean size.
        self.residual_head = (ResidualPointNet(h.residual_point_channels, h.residual_global_channels, n_cat,
                                               h.dropout) if h.residual else None)

    def kernel_backend(self, device: torch.device) -> Backend:
        """The 3DGC kernels this model uses on ``device`` (``native`` C++ on CPU when built, else ``torch``)."""
        return default_backend(device)

    def forward(self, points: torch.Tensor, category: torch.Tensor, object_mask: torch.Tensor | None = None,
                draws: Draws | None = None, reconstruct: bool | None = None) -> FSNetOutput:
        """Predict pose, size, segmentation and (training, or asked for) reconstruction.

        Args:
            points: (B, N, 3) float32, metres, camera frame, not centred.
            category: (B,) int64 category indices.
            object_mask: optional (B, N) bool/int: the points the pose heads use (training passes the
                ground-truth ``seg``); ``None`` uses the segmentation head's own prediction.
            draws: the pooling subsets and the head points' order (shared/model/draws.py); ``None`` draws
                them afresh in training and, in eval mode, gives every object the draws of
                ``config.eval_seed``: an object's output then depends on nothing else in its batch.
            reconstruct: compute ``reconstruction``; ``None`` does so in training mode only.
        """
        cfg = self.config
        B, N, _ = points.shape
        if draws is None:
            draws = (random_draws(B, N, cfg.encoder.pool_rate, points.device) if self.training else
                     averaging_draws(B, 1, cfg.eval_seed, N, cfg.encoder.pool_rate, points.device))
        net = self.network(points, category, draws, object_mask, self.training if reconstruct is None else reconstruct)
        return decode_outputs(self.representation, self.mean_size_m, cfg.loss.length_unit_m, net, category)

    def network(self, points: torch.Tensor, category: torch.Tensor, draws: Draws,
                object_mask: torch.Tensor | None = None, reconstruct: bool = False) -> NetworkOutput:
        """The raw outputs: :meth:`forward` before the post-processing (shapes as there; the draws and
        ``reconstruct`` explicit)."""
        cfg = self.config
        B, N, _ = points.shape
        if N // cfg.encoder.pool_rate**2 < 2 or N <= cfg.encoder.neighbours:
            raise ValueError(f"{N} points are too few for this network (k={cfg.encoder.neighbours}, two poolings "
                             f"by {cfg.encoder.pool_rate}); the preset samples {cfg.n_points}")
        if category.shape != (B,):
            raise ValueError(f"category must be (B,) = ({B},), got {tuple(category.shape)}")
        unit = cfg.loss.length_unit_m
        # The mean in float64, rounded once: the same bits in any backend (a float32 mean is summed in another
        # order by each), so the centred points, whose distance ties pick the neighbours, are the same bits in
        # an exported graph as here.
        origin = points.double().mean(dim=1, keepdim=True).to(points.dtype)
        x = points - origin
        onehot = F.one_hot(category, len(cfg.categories)).to(points.dtype)
        backend = self.kernel_backend(points.device)
        if cfg.encoder.kind == "pointnet":
            features = self.encoder(x, onehot)
        else:
            hierarchy = build_hierarchy(x, cfg.encoder.neighbours, cfg.encoder.pool_rate, backend, draws.pool)
            features = self.encoder(hierarchy, onehot, self.impl)

        seg_logits = self.segmentation_head(features, self.impl)
        mask = seg_logits.argmax(dim=-1) == 1 if object_mask is None else object_mask.bool()
        score = seg_logits[..., 1] - seg_logits[..., 0]
        selection = select_object_points(x, mask, score, cfg.head_points, cfg.min_segmented_points,
                                         draws.select)
        index = selection.index

        reconstruction = None
        if reconstruct:
            object_global = max_over(features.map_at(len(features.maps) - 1, index), 1)
            reconstruction = self.reconstruction_head(features, index, object_global, self.impl) * unit
        rotation_raw = self.rotation_head(features, index, self.impl)
        if self.residual_head is not None:
            local = (gather_points(x, index) - selection.centre[:, None, :]) / unit
            residual = self.residual_head(local, onehot)
        else:
            residual = x.new_zeros(B, 6)
        return NetworkOutput(
            seg_logits=seg_logits, object_index=index, object_count=selection.count, fallback=selection.fallback,
            centre_m=selection.centre + origin[:, 0], reconstruction=reconstruction, rotation_raw=rotation_raw,
            translation_residual=residual[:, :3], size_residual=residual[:, 3:])

    def estimate(self, points: torch.Tensor, category: torch.Tensor, draws_per_object: int = 1) -> AveragedPose:
        """Eval-mode poses of B objects, each the mean of its poses under ``draws_per_object`` seeded draws
        (seeds ``eval_seed`` onwards, so K = 1 is the plain forward), run as one batch of B * K
        (shared/model/averaging.py). Shapes as :meth:`forward`'s; returns (B, 3, 3), (B, 3), (B, 3)."""
        cfg = self.config
        return estimate_averaged(lambda p, c, d: self(p, c, draws=d), points, category, draws_per_object,
                                 cfg.eval_seed, cfg.encoder.pool_rate)

    def loss(self, out: FSNetOutput, batch: dict[str, torch.Tensor]) -> LossTerms:
        """Named loss terms and their weighted ``total`` (see :func:`fsnet.shared.model.losses.fsnet_loss`)."""
        return fsnet_loss(self.config, self.representation, self.mean_size_m, out, batch)


def decode_outputs(representation: RotationRepresentation, mean_size_m: torch.Tensor, length_unit_m: float,
                   net: NetworkOutput, category: torch.Tensor) -> FSNetOutput:
    """The post-processing of a forward pass: poses in metres from the raw outputs.

    Args:
        representation: the model's rotation representation (its ``decode``).
        mean_size_m: (n_categories, 3) the category mean sizes the size residual is relative to.
        length_unit_m: ``LossConfig.length_unit_m``, the unit of the residuals.
        net: the raw outputs of B objects.
        category: (B,) int64.
    """
    rotation = representation.decode(net.rotation_raw, category)
    vectors = representation.vectors(net.rotation_raw)
    size_m = mean_size_m.to(net.size_residual.dtype)[category] + net.size_residual * length_unit_m
    return FSNetOutput(
        **{f.name: getattr(net, f.name) for f in dataclasses.fields(net)}, rotation=rotation,
        translation_m=net.centre_m + net.translation_residual * length_unit_m, size_m=size_m.clamp_min(1e-3),
        green_vector=None if vectors is None else vectors[0], red_vector=None if vectors is None else vectors[1],
    )


def config_representation(config: FSNetConfig) -> RotationRepresentation:
    """The rotation representation of the network ``config`` describes (its categories' symmetry flags)."""
    symmetric = torch.tensor([c in config.symmetric_categories for c in config.categories])
    return make_representation(config.rotation, symmetric)
