"""3D graph convolution (3DGC) primitives: neighbours, directions and the neighbour aggregation.

CONVENTIONS
- Points are ``(B, N, 3)`` float tensors in any metric frame; 3DGC only ever sees differences of
  points normalised to unit length, so everything here is invariant to a shift and a positive
  uniform scale of the input (up to floating point and ties between equal distances).
- Neighbour lists are ``(B, N, K)`` int64 indices into the same sample's points, nearest first,
  never containing the point itself (``exclude_self``); ties keep the lower index.
- Support directions are ``(3, S * C)``: column ``s * C + c`` is support ``s`` of output channel ``c``
  (the layout of the public gcn3d.py). They are normalised by the caller.
- The aggregation of one graph convolution is, for every point ``i`` and output channel ``c``::

      out[b, i, c] = centre[b, i, c] + sum_s max_j relu(d_ij . u_sc) * f[b, nbr_ij, s * C + c]

  with ``d_ij`` the unit direction from point ``i`` to its neighbour ``j``. The surface convolution
  is the same with ``f = 1`` and no centre term.
- No gradient flows into point coordinates or directions: they are data, not learned.

Three implementations of the aggregation compute the same function:
``gcn_aggregate_reference`` materialises every ``(B, N, K, S * C)`` tensor like the public
gcn3d.py (the benchmark's baseline, and the ground truth of the tests); ``native`` is the fused
C++ kernel (CPU, float32/float64); ``torch`` loops over the K neighbours keeping a running maximum
(any device, the CUDA path and the CPU fallback). Both fast ones store only the arg-max neighbour
(uint8) for the backward pass.

The fast kernels are ``torch.library`` custom ops: ``fsnet::knn``, ``fsnet::gcn_aggregate`` (out and
arg-max) and its backward ``fsnet::gcn_aggregate_backward``, and ``fsnet::gcn_aggregate_inference`` (the out
alone, where nothing needs a gradient), each with a fake (shape) implementation, so
``torch.compile`` and ``torch.export`` see opaque ops instead of raw data pointers. An op's ``backend``
argument asks for a kernel; it runs ``native`` where that is possible (a CPU tensor of float32/float64 and
the library built), else ``torch``, so an exported program that names ``native`` runs on any machine.
The ``torch`` kernels are also what an ONNX graph computes in their place (shared/export/onnx.py).
"""

from __future__ import annotations

import ctypes
from typing import Literal

import torch

from fsnet.shared.model.native import load_kernels

Backend = Literal["native", "torch"]
_NATIVE_DTYPES = {torch.float32: "f32", torch.float64: "f64"}


def native_available() -> bool:
    """Whether the fused C++ kernels built and loaded on this machine."""
    return load_kernels() is not None


def default_backend(device: torch.device) -> Backend:
    """``native`` on a CPU where the kernels built, else ``torch``."""
    return "native" if device.type == "cpu" and native_available() else "torch"


def _ptr(t: torch.Tensor | None) -> ctypes.c_void_p | None:
    return None if t is None else ctypes.c_void_p(t.data_ptr())


def _native_fn(name: str, dtype: torch.dtype):
    lib = load_kernels()
    if lib is None:
        raise RuntimeError("native 3DGC kernels are not available on this machine")
    return getattr(lib, f"fsnet_{name}_{_NATIVE_DTYPES[dtype]}")


def _check_backend(backend: Backend, tensor: torch.Tensor) -> None:
    """Asking for the native kernels with data on another device than the CPU is a caller's error."""
    if backend == "native" and tensor.device.type != "cpu":
        raise ValueError(f"the native backend runs on the CPU, got a tensor on {tensor.device}")


def _runs_native(backend: str, tensor: torch.Tensor) -> bool:
    """Whether an op asked for ``backend`` runs the native kernel on ``tensor``: CPU float32/float64 where the
    library built. Other dtypes (bfloat16 under autocast) and devices take the torch kernels."""
    return (backend == "native" and tensor.device.type == "cpu" and tensor.dtype in _NATIVE_DTYPES
            and native_available())


# ---------------------------------------------------------------------------------------------------------
# Neighbours and directions
# ---------------------------------------------------------------------------------------------------------

def knn_indices(query: torch.Tensor, ref: torch.Tensor, k: int, exclude_self: bool,
                backend: Backend = "torch") -> torch.Tensor:
    """The ``k`` nearest reference points of every query point.

    Args:
        query: (B, Nq, 3) float points.
        ref: (B, Nr, 3) float points, same dtype and device. With ``exclude_self`` the query must be
            the reference set itself (``Nq == Nr``) and point ``i`` is never its own neighbour.
        k: neighbours per point, ``k <= Nr - exclude_self``.
    Returns:
        (B, Nq, k) int64 indices into ``ref``, nearest first; equal distances keep the lower index.
    """
    B, Nq, _ = query.shape
    Nr = ref.shape[1]
    if exclude_self and Nq != Nr:
        raise ValueError("exclude_self needs the query set to be the reference set")
    if not 1 <= k <= Nr - int(exclude_self):
        raise ValueError(f"cannot take {k} neighbours among {Nr} points (exclude_self={exclude_self})")
    _check_backend(backend, query)
    return torch.ops.fsnet.knn(query.detach(), ref.detach(), k, exclude_self, backend)


def squared_distances(query: torch.Tensor, ref: torch.Tensor, exclude_self: bool) -> torch.Tensor:
    """(B, Nq, 3), (B, Nr, 3) -> (B, Nq, Nr) squared distances, ``inf`` on the diagonal with ``exclude_self``.

    Explicit differences summed x, y, z in that order, each operation rounded (not the |a|^2 + |b|^2 - 2ab
    expansion, which is inexact for nearby points): the bits of the native kernel, so both find the same
    neighbours, ties included.
    """
    d = None
    for axis in range(3):
        diff = ref[:, None, :, axis] - query[:, :, None, axis]
        d = diff * diff if d is None else d + diff * diff
    if exclude_self:
        n = query.shape[1]
        d = d.masked_fill(torch.eye(n, dtype=torch.bool, device=d.device), float("inf"))
    return d


def knn_torch(query: torch.Tensor, ref: torch.Tensor, k: int, exclude_self: bool) -> torch.Tensor:
    """The torch kernel of :func:`knn_indices`: a stable sort keeps the lower index among equal distances (for one
    neighbour ``argmin``, which returns the first minimum, without the sort)."""
    d = squared_distances(query, ref, exclude_self)
    if k == 1:
        return d.argmin(dim=-1, keepdim=True)
    return d.argsort(dim=-1, stable=True)[..., :k].contiguous()


@torch.library.custom_op("fsnet::knn", mutates_args=())
def _knn_op(query: torch.Tensor, ref: torch.Tensor, k: int, exclude_self: bool, backend: str) -> torch.Tensor:
    if not _runs_native(backend, query):
        return knn_torch(query, ref, k, exclude_self)
    B, Nq, _ = query.shape
    q, r = query.contiguous(), ref.to(query.dtype).contiguous()
    out = torch.empty(B, Nq, k, dtype=torch.int64)
    _native_fn("knn", q.dtype)(_ptr(q), _ptr(r), B, Nq, ref.shape[1], k, int(exclude_self), _ptr(out),
                               torch.get_num_threads())
    return out


@_knn_op.register_fake
def _knn_fake(query, ref, k, exclude_self, backend):
    return query.new_empty(query.shape[0], query.shape[1], k, dtype=torch.int64)


def gather_points(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``values[b, index[b, ...]]``: (B, N, C) gathered by (B, ...) int64 indices -> (B, ..., C).

    Whole rows of the flattened (B * N, C) values, selected by offset indices: ``gather`` with an expanded
    index reads one index per element and took 15 times as long (1.5 ms against 0.09 ms for 512 rows of 1024).
    """
    B, N, C = values.shape
    flat = index.reshape(B, -1)
    flat = flat + torch.arange(0, B * N, N, device=index.device).unsqueeze(1)
    out = values.reshape(B * N, C).index_select(0, flat.reshape(-1))
    return out.view(*index.shape, C)


def gather_points_reference(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """:func:`gather_points` as the reference path computes it, ``torch.gather`` with an index expanded over the
    channels (the same values): the benchmark's eager baseline keeps the cost it was measured with."""
    B, _, C = values.shape
    out = values.gather(1, index.reshape(B, -1).unsqueeze(-1).expand(-1, -1, C))
    return out.view(*index.shape, C)


def neighbour_directions(points: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
    """Unit directions from each point to its neighbours.

    Args:
        points: (B, N, 3) float.
        nbr: (B, N, K) int64 neighbour indices.
    Returns:
        (B, N, K, 3), same dtype; a neighbour at the same position (a duplicate point) gives the zero
        vector, whose cosine with every support is 0.
    """
    with torch.no_grad():
        diff = gather_points(points, nbr) - points.unsqueeze(2)
        return torch.nn.functional.normalize(diff, dim=-1, eps=1e-12)


# ---------------------------------------------------------------------------------------------------------
# Aggregation: reference (materialising) implementation
# ---------------------------------------------------------------------------------------------------------

def gcn_aggregate_reference(dirs: torch.Tensor, nbr: torch.Tensor, support: torch.Tensor,
                            linear_out: torch.Tensor | None, channels: int) -> torch.Tensor:
    """3DGC aggregation written like the public gcn3d.py: every neighbour tensor is materialised.

    Args:
        dirs: (B, N, K, 3) unit neighbour directions.
        nbr: (B, N, K) int64 neighbour indices.
        support: (3, S * C) unit support directions.
        linear_out: (B, N, (S + 1) * C) output of the layer's linear map (centre channels first), or
            ``None`` for the surface convolution.
        channels: C.
    Returns:
        (B, N, C).
    """
    B, N, K, _ = dirs.shape
    S = support.shape[1] // channels
    theta = torch.relu(dirs @ support)  # (B, N, K, S*C)
    if linear_out is None:
        return theta.view(B, N, K, S, channels).max(dim=2).values.sum(dim=2)
    centre = linear_out[..., :channels]
    batch = torch.arange(B, device=nbr.device).view(B, 1, 1)
    neighbour_support = linear_out[..., channels:][batch, nbr]  # (B, N, K, S*C)
    activation = (theta * neighbour_support).view(B, N, K, S, channels)
    return centre + activation.max(dim=2).values.sum(dim=2)


# ---------------------------------------------------------------------------------------------------------
# Aggregation: fast implementations (custom ops with a custom backward, two kernels each)
# ---------------------------------------------------------------------------------------------------------

def torch_aggregate_forward(dirs: torch.Tensor, nbr: torch.Tensor, support: torch.Tensor,
                            linear_out: torch.Tensor | None, channels: int,
                            argmax: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """The torch kernel's forward: (out (B, N, C), arg-max (B, N, S * C) uint8), written out of place.

    ``argmax=False`` keeps the running maximum alone and leaves the arg-max zero: what an ONNX export computes
    in the custom op's place (shared/export/onnx.py), where nothing reads the arg-max (only the backward does),
    and which halves ONNX Runtime's time.
    """
    B, N, K, _ = dirs.shape
    SC = support.shape[1]
    S = SC // channels
    best = None
    arg = torch.zeros(B, N, SC, dtype=torch.uint8, device=dirs.device)
    feat = None if linear_out is None else linear_out[..., channels:]
    for j in range(K):
        v = torch.relu(dirs[:, :, j] @ support)  # (B, N, S*C)
        if feat is not None:
            v = v * gather_points(feat, nbr[:, :, j])
        if best is None:
            best = v
        elif argmax:
            better = v > best
            best = torch.where(better, v, best)
            arg = arg.masked_fill(better, j)
        else:
            best = torch.maximum(best, v)
    out = best.view(B, N, S, channels).sum(dim=2)
    if linear_out is not None:
        out = out + linear_out[..., :channels]
    return out, arg


def _torch_backward(dirs, nbr, support, linear_out, channels, grad_out, arg, need_feat):
    B, N, K, _ = dirs.shape
    SC = support.shape[1]
    S = SC // channels
    g = grad_out.repeat(1, 1, S)  # (B, N, S*C): d out[c] / d best[s*C + c] = 1
    grad_support = torch.zeros_like(support)
    grad_feat = torch.zeros(B, N, SC, dtype=grad_out.dtype, device=grad_out.device) if need_feat else None
    feat = None if linear_out is None else linear_out[..., channels:]
    for j in range(K):
        t = dirs[:, :, j] @ support
        active = (arg == j) & (t > 0)
        gj = torch.where(active, g, torch.zeros((), dtype=g.dtype, device=g.device))
        if feat is None:
            weight = gj
        else:
            fj = gather_points(feat, nbr[:, :, j])
            weight = gj * fj
            if grad_feat is not None:
                index = nbr[:, :, j].unsqueeze(-1).expand(-1, -1, SC)
                grad_feat.scatter_add_(1, index, gj * t)
        grad_support += torch.einsum("bnd,bns->ds", dirs[:, :, j], weight)
    if not need_feat:
        return None, grad_support
    return torch.cat([grad_out, grad_feat], dim=-1), grad_support


def _native_forward(dirs, nbr, support, linear_out, channels, argmax=True):
    B, N, K, _ = dirs.shape
    SC = support.shape[1]
    S = SC // channels
    dtype = dirs.dtype
    dirs, nbr, support = dirs.contiguous(), nbr.contiguous(), support.contiguous()
    out = torch.empty(B, N, channels, dtype=dtype)
    arg = torch.empty(B, N, SC, dtype=torch.uint8) if argmax else None
    if linear_out is None:
        feat = centre = None
        stride = 0
    else:
        # Rows may be further apart than their width (a slice of a wider tensor): read them in place.
        if linear_out.stride(-1) != 1 or linear_out.stride(0) != N * linear_out.stride(1):
            linear_out = linear_out.contiguous()
        stride = linear_out.stride(1)
        centre = linear_out
        feat = linear_out[..., channels:]
    _native_fn("gcn_forward", dtype)(_ptr(dirs), _ptr(nbr), _ptr(support), _ptr(feat), _ptr(centre), stride,
                                     B, N, K, S, channels, _ptr(out), _ptr(arg), torch.get_num_threads())
    return out, arg


def _native_backward(dirs, nbr, support, linear_out, channels, grad_out, arg, need_feat):
    B, N, K, _ = dirs.shape
    SC = support.shape[1]
    S = SC // channels
    dtype = dirs.dtype
    dirs, nbr, support = dirs.contiguous(), nbr.contiguous(), support.contiguous()
    grad_support = torch.empty_like(support)
    grad_linear = None
    feat = None
    stride = 0
    if linear_out is not None:
        linear_out = linear_out.contiguous()
        stride = linear_out.shape[-1]
        feat = linear_out[..., channels:]
        if need_feat:
            grad_linear = torch.empty_like(linear_out)
    grad_centre = grad_linear
    grad_feat = None if grad_linear is None else grad_linear[..., channels:]
    _native_fn("gcn_backward", dtype)(_ptr(dirs), _ptr(nbr), _ptr(support), _ptr(feat), stride, B, N, K, S,
                                      channels, _ptr(grad_out.contiguous()), _ptr(arg), _ptr(grad_centre),
                                      _ptr(grad_feat), _ptr(grad_support), torch.get_num_threads())
    return grad_linear, grad_support


@torch.library.custom_op("fsnet::gcn_aggregate", mutates_args=())
def _aggregate_op(dirs: torch.Tensor, nbr: torch.Tensor, support: torch.Tensor, linear_out: torch.Tensor | None,
                  channels: int, backend: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(out (B, N, C), arg-max neighbour (B, N, S * C) uint8): the aggregation and what its backward needs."""
    run = _native_forward if _runs_native(backend, dirs) else torch_aggregate_forward
    return run(dirs, nbr, support, linear_out, channels)


@_aggregate_op.register_fake
def _aggregate_fake(dirs, nbr, support, linear_out, channels, backend):
    B, N = dirs.shape[:2]
    return dirs.new_empty(B, N, channels), dirs.new_empty(B, N, support.shape[1], dtype=torch.uint8)


@torch.library.custom_op("fsnet::gcn_aggregate_inference", mutates_args=())
def _aggregate_inference_op(dirs: torch.Tensor, nbr: torch.Tensor, support: torch.Tensor,
                            linear_out: torch.Tensor | None, channels: int, backend: str) -> torch.Tensor:
    """The aggregation's output alone, for a call nothing differentiates: no arg-max kept (the native kernel's
    maximum in registers, 1.5 times as fast), the same values as ``fsnet::gcn_aggregate``."""
    run = _native_forward if _runs_native(backend, dirs) else torch_aggregate_forward
    return run(dirs, nbr, support, linear_out, channels, argmax=False)[0]


@_aggregate_inference_op.register_fake
def _aggregate_inference_fake(dirs, nbr, support, linear_out, channels, backend):
    return dirs.new_empty(dirs.shape[0], dirs.shape[1], channels)


@torch.library.custom_op("fsnet::gcn_aggregate_backward", mutates_args=())
def _aggregate_backward_op(dirs: torch.Tensor, nbr: torch.Tensor, support: torch.Tensor,
                           linear_out: torch.Tensor | None, channels: int, grad_out: torch.Tensor,
                           arg: torch.Tensor, need_feat: bool, backend: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(grad of linear_out, or an empty tensor where not needed; grad of support)."""
    run = _native_backward if _runs_native(backend, dirs) else _torch_backward
    grad_linear, grad_support = run(dirs, nbr, support, linear_out, channels, grad_out, arg, need_feat)
    return (support.new_empty(0) if grad_linear is None else grad_linear), grad_support


@_aggregate_backward_op.register_fake
def _aggregate_backward_fake(dirs, nbr, support, linear_out, channels, grad_out, arg, need_feat, backend):
    grad_linear = support.new_empty(0) if linear_out is None or not need_feat else linear_out.new_empty(
        linear_out.shape)
    return grad_linear, support.new_empty(support.shape)


def _aggregate_setup(ctx, inputs, output) -> None:
    dirs, nbr, support, linear_out, channels, backend = inputs
    ctx.save_for_backward(dirs, nbr, support, linear_out, output[1])
    ctx.channels, ctx.backend, ctx.has_linear = channels, backend, linear_out is not None


def _aggregate_backward(ctx, grad_out, _grad_arg):
    """Only the arg-max neighbour of every output is needed (no gradient into directions or indices)."""
    dirs, nbr, support, linear_out, arg = ctx.saved_tensors
    need_feat = ctx.has_linear and ctx.needs_input_grad[3]
    grad_linear, grad_support = torch.ops.fsnet.gcn_aggregate_backward(
        dirs, nbr, support, linear_out if ctx.has_linear else None, ctx.channels, grad_out.contiguous(), arg,
        need_feat, ctx.backend)
    return None, None, grad_support, grad_linear if need_feat else None, None, None


_aggregate_op.register_autograd(_aggregate_backward, setup_context=_aggregate_setup)


def gcn_aggregate(dirs: torch.Tensor, nbr: torch.Tensor, support: torch.Tensor, linear_out: torch.Tensor | None,
                  channels: int, backend: Backend) -> torch.Tensor:
    """The 3DGC aggregation without materialising ``(B, N, K, S * C)`` tensors (see the module docstring).

    Args:
        dirs: (B, N, K, 3) unit neighbour directions (no gradient).
        nbr: (B, N, K) int64 neighbour indices, ``K <= 255``.
        support: (3, S * C) unit support directions.
        linear_out: (B, N, (S + 1) * C) centre channels then support channels, or ``None`` (surface conv).
        channels: C.
        backend: ``native`` (CPU; float32/float64, other dtypes fall back to torch) or ``torch`` (any device).
    Returns:
        (B, N, C), differentiable in ``support`` and ``linear_out``.
    """
    if dirs.shape[2] > 255:
        raise ValueError("at most 255 neighbours (the arg-max is stored as uint8)")
    if support.shape[1] % channels:
        raise ValueError(f"support has {support.shape[1]} columns, not a multiple of {channels} channels")
    if linear_out is not None and linear_out.shape[-1] != channels + support.shape[1]:
        raise ValueError(f"linear_out has {linear_out.shape[-1]} channels, expected {channels + support.shape[1]}")
    _check_backend(backend, dirs)
    dtype = support.dtype if linear_out is None else linear_out.dtype
    dirs, support = dirs.to(dtype), support.to(dtype)
    if not (torch.is_grad_enabled() and (support.requires_grad or (linear_out is not None
                                                                   and linear_out.requires_grad))):
        return torch.ops.fsnet.gcn_aggregate_inference(dirs, nbr, support, linear_out, channels, backend)
    out, _ = torch.ops.fsnet.gcn_aggregate(dirs, nbr, support, linear_out, channels, backend)
    return out
