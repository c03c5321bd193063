"""One sort order for the network's random subsets and point selection: equal keys rank the lower index first.

torch's default sort leaves the order of equal keys unspecified, and equal keys happen (float32 draws tie
about once in 30 rows of 1028 points; the selection key ``1 + draw`` rounds neighbouring draws together).
A stable sort fixes the order. It is a custom op, ``fsnet::stable_argsort``, because ONNX has no stable sort:
an ONNX export replaces it by ``TopK`` over the whole row (shared/export/onnx.py), whose specified order for
equal keys is the same, the lower index first.
"""

from __future__ import annotations

import torch


@torch.library.custom_op("fsnet::stable_argsort", mutates_args=())
def _stable_argsort_op(keys: torch.Tensor, descending: bool) -> torch.Tensor:
    return keys.argsort(dim=-1, descending=descending, stable=True)


@_stable_argsort_op.register_fake
def _stable_argsort_fake(keys, descending):
    return keys.new_empty(keys.shape, dtype=torch.int64)


def stable_argsort(keys: torch.Tensor, descending: bool = False) -> torch.Tensor:
    """(..., N) keys -> (..., N) int64 indices that sort each row, equal keys in index order."""
    return torch.ops.fsnet.stable_argsort(keys.detach(), descending)


def stable_argsort_topk(keys: torch.Tensor, descending: bool) -> torch.Tensor:
    """The same order written as a full-row ``topk``: what the op becomes in an ONNX graph, where ``TopK`` ranks
    equal keys by the lower index (torch's own ``topk`` does not promise that, so eager code uses the op)."""
    return keys.topk(keys.shape[-1], dim=-1, largest=descending, sorted=True).indices
