"""3DGC: fast kernels against the materialising reference (values, gradients), neighbours, invariances."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from fsnet.shared.geometry.rotations import random_rotations
from fsnet.shared.model.draws import random_draws
from fsnet.shared.model.gcn3d import build_hierarchy, pool_features
from fsnet.shared.model.gcn_ops import (
    gcn_aggregate,
    gcn_aggregate_reference,
    knn_indices,
    native_available,
    neighbour_directions,
)
from fsnet.shared.model.native import unavailable_reason
from fsnet.shared.model.presets import cpu_config
from fsnet.shared.model.synthetic import synthetic_batch
from tests.common import assert_close

BACKENDS = ["torch", pytest.param("native", marks=pytest.mark.skipif(not native_available(),
                                                                     reason="no C++ compiler"))]


def test_native_kernels_build_here():
    # The CI machine has g++: the fast path must not silently degrade to the torch fallback there.
    assert native_available(), unavailable_reason()


def _problem(B=2, N=60, K=7, S=3, C=5, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    points = torch.randn(B, N, 3, generator=g, dtype=dtype)
    nbr = knn_indices(points, points, K, exclude_self=True)
    dirs = neighbour_directions(points, nbr)
    support = F.normalize(torch.randn(3, S * C, generator=g, dtype=dtype), dim=0).requires_grad_()
    linear_out = torch.randn(B, N, (S + 1) * C, generator=g, dtype=dtype, requires_grad=True)
    return dirs, nbr, support, linear_out, C


@pytest.mark.parametrize("backend", BACKENDS)
def test_knn_matches_brute_force(backend):
    g = torch.Generator().manual_seed(1)
    q = torch.randn(3, 40, 3, generator=g, dtype=torch.float64)
    r = torch.randn(3, 55, 3, generator=g, dtype=torch.float64)
    brute = ((q[:, :, None] - r[:, None]) ** 2).sum(-1).argsort(-1)[..., :6]
    assert torch.equal(knn_indices(q, r, 6, exclude_self=False, backend=backend), brute)
    self_brute = ((q[:, :, None] - q[:, None]) ** 2).sum(-1)
    self_brute.diagonal(dim1=1, dim2=2).fill_(float("inf"))
    got = knn_indices(q, q, 5, exclude_self=True, backend=backend)
    assert torch.equal(got, self_brute.argsort(-1)[..., :5])
    assert not (got == torch.arange(40)[None, :, None]).any()


def test_knn_rejects_too_few_points():
    p = torch.randn(1, 5, 3)
    with pytest.raises(ValueError, match="neighbours"):
        knn_indices(p, p, 5, exclude_self=True)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("surface", [False, True])
# S * C = 15: the native kernels' vector tiles wrap past C and leave a remainder done one support at a time;
# S * C = 112: whole tiles, each within one support's channels.
@pytest.mark.parametrize("supports, channels", [(3, 5), (7, 16)])
def test_fast_aggregation_matches_reference_values_and_gradients(backend, surface, supports, channels):
    dirs, nbr, support, linear_out, C = _problem(S=supports, C=channels)
    lin = None if surface else linear_out
    ref = gcn_aggregate_reference(dirs, nbr, support, lin, C)
    fast = gcn_aggregate(dirs, nbr, support, lin, C, backend)
    assert_close(fast.detach(), ref.detach(), atol=1e-12, what="forward")
    weight = torch.randn_like(ref)  # a generic upstream gradient
    inputs = [support] if surface else [support, linear_out]
    g_ref = torch.autograd.grad((ref * weight).sum(), inputs)
    g_fast = torch.autograd.grad((fast * weight).sum(), inputs)
    for a, b, name in zip(g_fast, g_ref, ["support", "linear_out"], strict=False):
        assert b.abs().sum() > 0, f"reference gradient of {name} is zero: the test would prove nothing"
        assert_close(a, b, atol=1e-12, what=f"d/d{name}")


@pytest.mark.parametrize("backend", BACKENDS)
def test_fast_aggregation_gradcheck(backend):
    dirs, nbr, support, linear_out, C = _problem(B=1, N=20, K=4, S=2, C=3)
    assert torch.autograd.gradcheck(lambda s, y: gcn_aggregate(dirs, nbr, s, y, C, backend), (support, linear_out))


@pytest.mark.parametrize("backend", BACKENDS)
def test_fast_aggregation_float32_close_to_float64_reference(backend):
    dirs, nbr, support, linear_out, C = _problem(N=200, K=10, S=7, C=16)
    ref = gcn_aggregate_reference(dirs, nbr, support, linear_out, C)
    fast = gcn_aggregate(dirs.float(), nbr, support.float(), linear_out.float(), C, backend)
    assert fast.dtype == torch.float32
    assert_close(fast.detach(), ref.detach(), atol=1e-5, what="float32 forward")


def test_aggregation_reads_a_strided_linear_output_in_place():
    dirs, nbr, support, linear_out, C = _problem()
    wide = torch.randn(2, 60, linear_out.shape[-1] + 4, dtype=torch.float64)
    view = wide[..., 2:2 + linear_out.shape[-1]]  # row stride != width
    ref = gcn_aggregate_reference(dirs, nbr, support, view, C)
    for backend in ("torch", "native") if native_available() else ("torch",):
        assert_close(gcn_aggregate(dirs, nbr, support, view, C, backend).detach(), ref.detach(), atol=1e-12)


def _pool_draws(batch: int, n_points: int, seed: int) -> tuple[torch.Tensor, ...]:
    return random_draws(batch, n_points, 4, "cpu", torch.Generator().manual_seed(seed)).pool


def _pooled_reference(points: torch.Tensor, features: torch.Tensor, kept: torch.Tensor, neighbours: int,
                      include_self: bool) -> torch.Tensor:
    """Pooling as the public gcn3d.py ``Pool_layer`` does it, one point at a time: the max over the
    ``neighbours`` nearest *other* points (by brute-force distances), then the kept subset."""
    out = torch.empty(kept.shape[0], kept.shape[1], features.shape[-1], dtype=features.dtype)
    for b in range(kept.shape[0]):
        for row, i in enumerate(kept[b].tolist()):
            d = (points[b] - points[b, i]).square().sum(-1)
            d[i] = float("inf")
            window = d.argsort()[:neighbours]
            if include_self:
                window = torch.cat([torch.tensor([i]), window])
            out[b, row] = features[b, window].max(0).values
    return out


@pytest.mark.parametrize("include_self", [False, True])
def test_pooling_matches_the_public_codes_rule(include_self):
    g = torch.Generator().manual_seed(2)
    points = torch.randn(2, 64, 3, generator=g, dtype=torch.float64)
    h = build_hierarchy(points, 10, 4, "torch", _pool_draws(2, 64, 3))
    feats = torch.randn(2, 64, 8, generator=g, dtype=torch.float64)
    fast = pool_features(feats, h.levels[0], h.kept[0], 4, include_self, "torch", "fast")
    ref = pool_features(feats, h.levels[0], h.kept[0], 4, include_self, "torch", "reference")
    assert torch.equal(fast, ref)
    assert torch.equal(fast, _pooled_reference(points, feats, h.kept[0], 4, include_self))


def test_pooling_searches_its_own_neighbours_on_a_sparse_level():
    # 64 points pooled by 4: the second level has 16 points and k = min(10, 16 // 8) = 2 graph
    # neighbours, but pooling still maxes over 4 (the public code searches them at every pooling).
    g = torch.Generator().manual_seed(5)
    points = torch.randn(2, 64, 3, generator=g, dtype=torch.float64)
    h = build_hierarchy(points, 10, 4, "torch", _pool_draws(2, 64, 1))
    level = h.levels[1]
    assert level.nbr.shape[-1] == 2
    feats = torch.randn(2, 16, 8, generator=g, dtype=torch.float64)
    pooled = pool_features(feats, level, h.kept[1], 4, False, "torch", "fast")
    assert torch.equal(pooled, _pooled_reference(level.points, feats, h.kept[1], 4, False))


def test_hierarchy_levels_subsets_and_upsampling():
    points = torch.randn(2, 128, 3, dtype=torch.float64)
    h = build_hierarchy(points, 10, 4, "torch", _pool_draws(2, 128, 0))
    assert [lv.points.shape[1] for lv in h.levels] == [128, 32, 8]
    assert [lv.nbr.shape[2] for lv in h.levels] == [10, 4, 1]  # k = min(10, N / 8) after pooling
    for b in range(2):
        assert len(set(h.kept[0][b].tolist())) == 32  # a subset, no repeats
    assert torch.equal(h.levels[1].points[0], points[0, h.kept[0][0]])
    # up[1] maps every original point to its nearest level-1 point; kept points map to themselves.
    d = torch.cdist(points, h.levels[1].points)
    assert torch.equal(h.up[1], d.argmin(-1))
    assert torch.equal(h.up[1].gather(1, h.kept[0]), torch.arange(32).expand(2, 32))


# --------------------------------------------------------------------------------------------------
# Invariances of the encoder (float64, eval mode, the same pooling draw)
# --------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def encoder_setup():
    torch.manual_seed(0)
    model = cpu_config().setup().double().eval()
    batch = synthetic_batch(256, 2, seed=4)
    return model, batch["points"].double(), batch["category"]


def _features(model, points, category, seed=11):
    x = points - points.mean(dim=1, keepdim=True)
    h = build_hierarchy(x, 10, 4, model.kernel_backend(points.device), _pool_draws(len(x), x.shape[1], seed))
    onehot = F.one_hot(category, 6).double()
    return model.encoder(h, onehot, "fast").maps


def test_encoder_invariant_to_shift_and_uniform_scale(encoder_setup):
    model, points, category = encoder_setup
    base = _features(model, points, category)
    moved = _features(model, 3.7 * points + torch.tensor([0.3, -1.2, 4.0], dtype=torch.float64), category)
    for a, b in zip(base, moved, strict=True):
        assert_close(b.detach(), a.detach(), atol=1e-9, rtol=1e-9)


def test_encoder_rotation_equivariant_with_rotated_supports(encoder_setup):
    """Rotating the points and every support direction by the same R leaves every feature unchanged.

    3DGC features are not rotation-invariant (supports are fixed in the camera frame, which is what
    lets the decoders read the rotation); they depend only on the points relative to the supports.
    """
    model, points, category = encoder_setup
    R = torch.from_numpy(random_rotations(1, np.random.default_rng(5))[0])
    base = _features(model, points, category)
    rotated_model = copy.deepcopy(model)
    with torch.no_grad():
        for name, p in rotated_model.encoder.named_parameters():
            if name.endswith("directions"):
                p.copy_(R @ p)
    same = _features(rotated_model, points @ R.T, category)
    for a, b in zip(base, same, strict=True):
        assert_close(b.detach(), a.detach(), atol=1e-9, rtol=1e-9)
    changed = _features(model, points @ R.T, category)
    assert (changed[-1] - base[-1]).abs().max() > 1e-2  # without rotating the supports the features move


def test_model_outputs_invariant_and_equivariant_to_shift_and_scale(encoder_setup):
    model, points, category = encoder_setup
    out = model(points, category)
    shift = torch.tensor([0.05, -0.02, 0.3], dtype=torch.float64)
    shifted = model(points + shift, category)
    scaled = model(2.0 * points, category)
    for other in (shifted, scaled):
        assert_close(other.seg_logits.detach(), out.seg_logits.detach(), atol=1e-8, what="seg")
        assert_close(other.rotation.detach(), out.rotation.detach(), atol=1e-8, what="rotation")
    # Translation = mean of the segmented points + a residual of the centred points: equivariant to shift.
    assert_close(shifted.translation_m.detach(), (out.translation_m + shift).detach(), atol=1e-8)
    assert_close(shifted.size_m.detach(), out.size_m.detach(), atol=1e-8)


def test_bfloat16_takes_the_torch_kernels():
    dirs, nbr, support, linear_out, C = _problem()
    ref = gcn_aggregate_reference(dirs, nbr, support, linear_out, C)
    out = gcn_aggregate(dirs, nbr, support.bfloat16(), linear_out.bfloat16(), C, "native")
    assert out.dtype == torch.bfloat16
    assert_close(out.detach().double(), ref.detach(), atol=0.1)


def test_kernel_loader_falls_back_without_a_compiler(monkeypatch, tmp_path):
    import fsnet.shared.model.native as native

    monkeypatch.setattr(native, "_loaded", None)
    monkeypatch.setattr(native, "_failed", None)
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("FSNET_KERNEL_CACHE", str(tmp_path / "cache"))
    assert native.load_kernels() is None
    assert "no-such-compiler" in native.unavailable_reason()
    monkeypatch.setattr(native, "_failed", None)
    monkeypatch.setattr(native, "SOURCE", tmp_path / "missing.cpp")
    assert native.load_kernels() is None and "not installed" in native.unavailable_reason()
