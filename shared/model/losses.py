"""FS-Net training losses: segmentation CE, Chamfer reconstruction, rotation, translation and size residuals.

Every term is a scalar averaged over the batch; each per-sample term is a squared Euclidean distance
(summed over coordinates), so the terms read as distances: ``rec``, ``trans`` and ``size`` in
``length_unit_m`` squared (cm^2 by default), ``rot`` in the representation's own units squared (for
FVR: ``L^2``, so the lengths weigh the rotation term as in the paper's search). ``total`` is
``sum(weight * term)`` with the weights of ``LossConfig``.

Batch keys (the training data path's contract): ``points`` (B, N, 3) camera frame metres, ``category``
(B,), ``seg`` (B, N) {0, 1}, ``rotation`` (B, 3, 3), ``translation_m`` (B, 3), ``size_m`` (B, 3),
``symmetric`` (B,) bool.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from fsnet.shared.model.config import FSNetConfig
from fsnet.shared.model.gcn_ops import default_backend, gather_points, knn_indices
from fsnet.shared.model.representations import RotationRepresentation

if TYPE_CHECKING:
    from fsnet.shared.model.fsnet import FSNetOutput

LossTerms = dict[str, torch.Tensor]
TERMS = ("seg", "rec", "rot", "trans", "size")
BATCH_KEYS = ("points", "category", "seg", "rotation", "translation_m", "size_m", "symmetric")


def chamfer_distance(pred: torch.Tensor, target: torch.Tensor, target_mask: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """Symmetric Chamfer distance with squared distances, both directions averaged (the paper's L_rec / |M|).

    Args:
        pred: (B, M, 3) predicted points.
        target: (B, N, 3) target points; only those with ``target_mask`` count.
        target_mask: (B, N) bool.
    Returns:
        (B,) distances (0 where a sample has no target point) and (B,) bool: the sample had one.

    The nearest points are found without a gradient by the 3DGC kNN (no (B, M, N) tensor: at the paper's
    training batch that was 67 MB per tensor and about a tenth of a step); the distances to them are then
    computed again, differentiably, from the points.
    """
    valid = target_mask.bool()
    backend = default_backend(pred.device)
    with torch.no_grad():
        # Masked-out targets at infinity are never the nearest; a sample without any gets index 0 (and no loss).
        hidden = target.masked_fill(~valid[..., None], float("inf"))
        nearest_target = knn_indices(pred, hidden, 1, exclude_self=False, backend=backend)[..., 0].clamp_min(0)
        nearest_pred = knn_indices(target, pred, 1, exclude_self=False, backend=backend)[..., 0]
    pred_to_target = (pred - gather_points(target, nearest_target)).square().sum(dim=-1).mean(dim=1)
    target_to_pred = (gather_points(pred, nearest_pred) - target).square().sum(dim=-1)
    n = valid.sum(dim=1)
    target_to_pred = (target_to_pred * valid).sum(dim=1) / n.clamp_min(1)
    has = n > 0
    return torch.where(has, pred_to_target + target_to_pred, torch.zeros_like(target_to_pred)), has


def elementwise_loss(kind: str, beta: float, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Squared error (``mse``) or smooth L1 with threshold ``beta``, elementwise, same shape as the inputs."""
    if kind == "mse":
        return (pred - target).square()
    return F.smooth_l1_loss(pred, target, reduction="none", beta=beta)


def _masked_mean(values: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    return (values * weight).sum() / weight.sum().clamp_min(1)


def fsnet_loss(config: FSNetConfig, representation: RotationRepresentation, mean_size_m: torch.Tensor,
               out: FSNetOutput, batch: dict[str, torch.Tensor]) -> LossTerms:
    """The FS-Net loss of one batch: ``{seg, rec, rot, trans, size, total}`` scalar tensors.

    Args:
        config: the model config (weights and units in ``config.loss``).
        representation: the model's rotation representation.
        mean_size_m: (n_categories, 3) category mean sizes.
        out: the model's output for ``batch`` (run with ``object_mask=batch['seg']`` for training).
        batch: see the module docstring.
    """
    missing = [k for k in BATCH_KEYS if k not in batch]
    if missing:
        raise KeyError(f"the batch lacks {missing}; the loss needs {list(BATCH_KEYS)}")
    if out.reconstruction is None:
        raise ValueError("the output has no reconstruction (an eval-mode forward skips it): run the model in "
                         "training mode or with reconstruct=True")
    lc = config.loss
    unit = lc.length_unit_m
    dtype = out.seg_logits.dtype
    category = batch["category"]
    seg = batch["seg"].long()
    object_mask = seg == 1

    terms: LossTerms = {"seg": F.cross_entropy(out.seg_logits.reshape(-1, 2), seg.reshape(-1))}

    t_gt = batch["translation_m"].to(dtype)
    observed = (batch["points"].to(dtype) - t_gt[:, None, :]) / unit
    rec, has_object = chamfer_distance(out.reconstruction / unit, observed, object_mask)
    terms["rec"] = _masked_mean(rec, has_object.to(dtype))

    target, mask = representation.encode(batch["rotation"].to(dtype), category, batch["symmetric"].bool())
    per_entry = elementwise_loss(lc.rotation_loss, lc.smooth_l1_beta, out.rotation_raw, target)
    terms["rot"] = (per_entry * mask).sum(dim=1).mean()

    t_res = (t_gt - out.centre_m) / unit
    terms["trans"] = (out.translation_residual - t_res).square().sum(dim=1).mean()
    s_res = (batch["size_m"].to(dtype) - mean_size_m.to(dtype)[category]) / unit
    terms["size"] = (out.size_residual - s_res).square().sum(dim=1).mean()

    weights = {"seg": lc.seg, "rec": lc.rec, "rot": lc.rot, "trans": lc.trans, "size": lc.size}
    terms["total"] = sum(weights[name] * terms[name] for name in TERMS)
    return terms
