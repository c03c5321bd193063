"""The fused 3DGC kernels as torch.library custom ops: registration (opcheck), torch.compile, torch.export."""

from __future__ import annotations

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from fsnet.shared.model.draws import random_draws
from fsnet.shared.model.gcn3d import GraphConv, build_hierarchy
from fsnet.shared.model.gcn_ops import (
    gcn_aggregate,
    knn_indices,
    knn_torch,
    native_available,
)
from tests.common import assert_close
from tests.shared.test_model_gcn import BACKENDS, _problem


@pytest.mark.parametrize("backend", BACKENDS)
def test_knn_op_passes_opcheck(backend):
    points = torch.randn(2, 30, 3, dtype=torch.float64)
    other = torch.randn(2, 12, 3, dtype=torch.float64)
    torch.library.opcheck(torch.ops.fsnet.knn.default, (points, points, 5, True, backend))
    torch.library.opcheck(torch.ops.fsnet.knn.default, (points, other, 1, False, backend))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("surface", [False, True])
def test_aggregate_op_passes_opcheck(backend, surface):
    # opcheck runs the schema, fake-tensor, autograd-registration and AOT-dispatch checks (the last compares
    # the gradients of the traced op with eager ones).
    dirs, nbr, support, linear_out, C = _problem(N=40, K=6, S=3, C=4)
    args = (dirs, nbr, support, None if surface else linear_out, C, backend)
    torch.library.opcheck(torch.ops.fsnet.gcn_aggregate.default, args)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("surface", [False, True])
def test_inference_aggregate_op_passes_opcheck_and_equals_the_differentiable_one(backend, surface):
    dirs, nbr, support, linear_out, C = _problem(N=40, K=6, S=3, C=4)
    args = (dirs, nbr, support.detach(), None if surface else linear_out.detach(), C, backend)
    torch.library.opcheck(torch.ops.fsnet.gcn_aggregate_inference.default, args)
    out, _ = torch.ops.fsnet.gcn_aggregate(*args)
    assert torch.equal(torch.ops.fsnet.gcn_aggregate_inference(*args), out)


class _OpLog(TorchDispatchMode):
    def __init__(self):
        super().__init__()
        self.ops: list[str] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.ops.append(str(func))
        return func(*args, **(kwargs or {}))


def test_aggregation_keeps_the_arg_max_only_where_a_gradient_is_wanted():
    dirs, nbr, support, linear_out, C = _problem(N=40, K=6, S=3, C=4)
    calls = {}
    for name, grad, lin in (("no_grad", False, linear_out), ("grad", True, linear_out),
                            ("constant input", True, linear_out.detach())):
        with torch.set_grad_enabled(grad), _OpLog() as log:
            gcn_aggregate(dirs, nbr, support.detach() if name == "constant input" else support, lin, C, "torch")
        calls[name] = {op for op in log.ops if op.startswith("fsnet.")}
    assert calls == {"no_grad": {"fsnet.gcn_aggregate_inference.default"},
                     "grad": {"fsnet.gcn_aggregate.default"},
                     "constant input": {"fsnet.gcn_aggregate_inference.default"}}


@pytest.mark.parametrize("backend", BACKENDS)
def test_aggregate_backward_op_passes_opcheck(backend):
    dirs, nbr, support, linear_out, C = _problem(N=40, K=6, S=3, C=4)
    out, arg = torch.ops.fsnet.gcn_aggregate(dirs, nbr, support, linear_out, C, backend)
    grad = torch.randn_like(out)
    for need_feat in (True, False):
        torch.library.opcheck(torch.ops.fsnet.gcn_aggregate_backward.default,
                              (dirs, nbr, support.detach(), linear_out.detach(), C, grad, arg, need_feat, backend))


def test_knn_kernels_agree_on_ties():
    # A grid with every point twice: distances tie everywhere (duplicates at 0, grid steps equal). Both kernels
    # keep the lower index among equal distances, so they return the same lists, not just equally near ones.
    axis = torch.arange(4, dtype=torch.float32) * 0.01
    grid = torch.cartesian_prod(axis, axis, axis)
    points = torch.cat([grid, grid])[torch.randperm(128, generator=torch.Generator().manual_seed(0))][None]
    expected = knn_torch(points, points, 10, True)
    d = (points[0, :, None] - points[0, None]).square().sum(-1)
    d.fill_diagonal_(float("inf"))
    assert (d.gather(1, expected[0]) == d.sort(dim=-1).values[:, :10]).all()  # the nearest, in order
    for backend in ("torch", "native") if native_available() else ("torch",):
        assert torch.equal(knn_indices(points, points, 10, True, backend), expected), backend


class _Layer(torch.nn.Module):
    """One graph convolution on a neighbour graph, the way the encoder runs it."""

    def __init__(self, backend: str) -> None:
        super().__init__()
        self.conv = GraphConv(8, 6, 3).double()
        self.backend = backend

    def forward(self, points: torch.Tensor, features: torch.Tensor, pool_draw: torch.Tensor) -> torch.Tensor:
        hierarchy = build_hierarchy(points, 6, 4, self.backend, (pool_draw, pool_draw[:, :pool_draw.shape[1] // 4]))
        return self.conv(hierarchy.levels[0], features, self.backend, "fast")


def _layer_inputs(B=2, N=48):
    g = torch.Generator().manual_seed(3)
    points = torch.randn(B, N, 3, generator=g, dtype=torch.float64)
    features = torch.randn(B, N, 8, generator=g, dtype=torch.float64)
    return points, features, random_draws(B, N, 4, "cpu", g).pool[0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_export_keeps_the_ops_opaque_and_matches_eager(backend):
    torch.manual_seed(0)
    layer = _Layer(backend).eval()
    args = _layer_inputs()
    batch = torch.export.Dim("batch", min=1, max=64)
    program = torch.export.export(layer, args, dynamic_shapes=({0: batch}, {0: batch}, {0: batch}))
    targets = {str(n.target) for n in program.graph.nodes if n.op == "call_function"}
    assert {"fsnet.knn.default", "fsnet.gcn_aggregate.default"} <= targets
    with torch.no_grad():
        assert torch.equal(program.module()(*args), layer(*args))
        other = _layer_inputs(B=5)
        assert torch.equal(program.module()(*other), layer(*other))  # another batch size, same graph


@pytest.mark.parametrize("backend", BACKENDS)
def test_compiled_layer_matches_eager_values_and_gradients(backend):
    torch.manual_seed(0)
    layer = _Layer(backend)
    compiled = torch.compile(layer, fullgraph=True, backend="aot_eager")  # fullgraph: no graph break at the ops
    args = _layer_inputs()
    eager_out = layer(*args)
    eager_grads = torch.autograd.grad(eager_out.square().sum(), list(layer.parameters()))
    compiled_out = compiled(*args)
    compiled_grads = torch.autograd.grad(compiled_out.square().sum(), list(layer.parameters()))
    assert_close(compiled_out.detach(), eager_out.detach(), atol=1e-12)
    for a, b in zip(compiled_grads, eager_grads, strict=True):
        assert b.abs().sum() > 0
        assert_close(a, b, atol=1e-12)


def test_native_request_off_the_cpu_is_refused():
    meta = torch.empty(1, 20, 3, device="meta")
    with pytest.raises(ValueError, match="native backend runs on the CPU"):
        knn_indices(meta, meta, 3, True, "native")
    with pytest.raises(ValueError, match="native backend runs on the CPU"):
        gcn_aggregate(torch.empty(1, 20, 3, 3, device="meta"), torch.empty(1, 20, 3, dtype=torch.int64,
                      device="meta"), torch.empty(3, 4, device="meta"), None, 4, "native")
