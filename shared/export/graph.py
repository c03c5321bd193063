"""The exported graph: ``FSNet.network`` as a function of five named tensors, captured by ``torch.export``.

CONVENTIONS
- Inputs, in order (B, the batch, is the one dynamic dimension, any size from 1; N = ``n_points``):
  ``points`` (B, N, 3) float32, metres, camera frame, not centred (the object crop); ``category`` (B,) int64;
  ``pool_draw_0`` (B, N) and ``pool_draw_1`` (B, N // pool_rate) float32, the pooling draws; ``select_draw``
  (B, N) float32, the order of the head points (shared/model/draws.py: an exported model is as random as the
  draws it is given, and eval-mode answers give every object the draws of ``eval_seed``).
- Outputs, in order: the fields of :class:`~fsnet.shared.model.fsnet.NetworkOutput` but the
  reconstruction, which serving never reads (the graph skips its head). The poses come from them through
  :func:`~fsnet.shared.model.fsnet.decode_outputs`, outside the graph (shared/export/runtime.py).
- The graph is captured in eval mode (BatchNorm running statistics, no dropout), under ``torch.no_grad``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn as nn

from fsnet.shared.model.draws import Draws, averaging_draws
from fsnet.shared.model.fsnet import FSNet, NetworkOutput
from fsnet.shared.model.synthetic import synthetic_batch

INPUT_NAMES = ("points", "category", "pool_draw_0", "pool_draw_1", "select_draw")
OUTPUT_NAMES = tuple(f.name for f in dataclasses.fields(NetworkOutput) if f.name != "reconstruction")
#: The name of the dynamic first dimension, in the sidecar and in an ONNX graph.
BATCH = "batch"


class NetworkGraph(nn.Module):
    """``model.network`` with the draws as three tensors and a tuple out: what ``torch.export`` captures."""

    def __init__(self, model: FSNet) -> None:
        super().__init__()
        self.model = model

    def forward(self, points: torch.Tensor, category: torch.Tensor, pool_draw_0: torch.Tensor,
                pool_draw_1: torch.Tensor, select_draw: torch.Tensor) -> tuple[torch.Tensor, ...]:
        net = self.model.network(points, category, Draws((pool_draw_0, pool_draw_1), select_draw))
        return tuple(getattr(net, name) for name in OUTPUT_NAMES)


def graph_inputs(points: torch.Tensor, category: torch.Tensor, draws: Draws) -> tuple[torch.Tensor, ...]:
    """The five inputs in :data:`INPUT_NAMES` order."""
    if len(draws.pool) != 2:
        raise ValueError(f"an exported network takes two pooling draws, got {len(draws.pool)}")
    return points, category, *draws.pool, draws.select


def network_output(values: Sequence[torch.Tensor]) -> NetworkOutput:
    """The graph's outputs, in :data:`OUTPUT_NAMES` order, as a :class:`NetworkOutput`."""
    return NetworkOutput(**dict(zip(OUTPUT_NAMES, values, strict=True)), reconstruction=None)


def example_inputs(model: FSNet, batch: int = 2) -> tuple[torch.Tensor, ...]:
    """Synthetic crops of the model's point count with eval-mode draws: the inputs an export traces with."""
    cfg = model.config
    crops = synthetic_batch(cfg.n_points, batch, seed=0)
    draws = averaging_draws(batch, 1, cfg.eval_seed, cfg.n_points, cfg.encoder.pool_rate, "cpu")
    return graph_inputs(crops["points"], crops["category"], draws)


def capture(model: FSNet) -> torch.export.ExportedProgram:
    """The eval-mode network as an ``ExportedProgram`` with a dynamic batch; the 3DGC kernels stay custom ops."""
    graph = NetworkGraph(model.eval()).eval()
    batch = torch.export.Dim(BATCH, min=1)
    with torch.no_grad():
        return torch.export.export(graph, example_inputs(model), dynamic_shapes=tuple({0: batch}
                                                                                     for _ in INPUT_NAMES))


def tensor_specs(names: Sequence[str], tensors: Sequence[torch.Tensor]) -> list[dict[str, Any]]:
    """Name, shape (the first dimension :data:`BATCH`) and dtype of each tensor, as the sidecar lists them."""
    return [{"name": name, "shape": [BATCH, *t.shape[1:]], "dtype": str(t.dtype).removeprefix("torch.")}
            for name, t in zip(names, tensors, strict=True)]
