"""The whole network: the output contract, fast vs reference, point selection, losses, a tiny overfit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from fsnet.shared.geometry.rotations import is_rotation_matrix, rotation_error_deg
from fsnet.shared.model import FSNet, FSNetConfig, HeadsConfig, RotationConfig, preset_config
from fsnet.shared.model.draws import random_draws
from fsnet.shared.model.losses import chamfer_distance
from fsnet.shared.model.selection import select_object_points
from fsnet.shared.model.synthetic import synthetic_batch
from tests.common import assert_close


@pytest.fixture(scope="module")
def batch():
    return synthetic_batch(512, 6, seed=0)


def test_output_contract(batch):
    torch.manual_seed(0)
    cfg = preset_config("cpu")
    model = cfg.setup().eval()
    out = model(batch["points"], batch["category"])
    B, N, M = 6, 512, cfg.head_points
    assert out.seg_logits.shape == (B, N, 2)
    assert out.reconstruction is None and out.object_index.shape == (B, M)  # eval mode skips the auxiliary head
    assert out.rotation_raw.shape == (B, 12)
    assert out.rotation.shape == (B, 3, 3) and is_rotation_matrix(out.rotation.double().detach().numpy(), 1e-5)
    assert out.translation_m.shape == (B, 3) and out.size_m.shape == (B, 3)
    assert out.green_vector.shape == (B, 3) and out.red_vector.shape == (B, 3)
    assert (out.size_m > 0).all()
    for field in dataclasses.fields(out):
        value = getattr(out, field.name)
        assert value is None or value.device == batch["points"].device
    asked = model(batch["points"], batch["category"], reconstruct=True)
    assert asked.reconstruction.shape == (B, M, 3)
    for field in dataclasses.fields(out):  # the head only adds its output: everything else is the same bits
        if field.name != "reconstruction" and getattr(out, field.name) is not None:
            assert torch.equal(getattr(out, field.name), getattr(asked, field.name)), field.name
    with pytest.raises(ValueError, match="reconstruct=True"):
        model.loss(out, batch)
        if value.is_floating_point():
            assert torch.isfinite(value).all(), field.name
    # A representation without vectors leaves them out.
    quat = FSNetConfig(preset="cpu", n_points=512, encoder=cfg.encoder, heads=cfg.heads,
                       rotation=RotationConfig(name="quaternion", decoupled=False)).setup().eval()
    assert quat(batch["points"], batch["category"]).green_vector is None


def test_paper_preset_runs_and_has_the_paper_widths():
    cfg = preset_config("paper")
    assert (cfg.n_points, cfg.encoder.surface_channels, cfg.encoder.channels) == (1028, 128, (128, 256, 256, 512))
    assert (cfg.encoder.supports, cfg.encoder.neighbours) == (7, 10)
    model = cfg.setup().eval()
    b = synthetic_batch(1028, 2, seed=1)
    with torch.inference_mode():
        out = model(b["points"], b["category"])
    assert out.seg_logits.shape == (2, 1028, 2) and out.rotation.shape == (2, 3, 3)
    # Per-point feature width as in GPV-Pose: 128 + 128 + 256 + 256 + 512 + 6 one-hot.
    assert model.segmentation_head.mlp.first.in_features == 1286 + 512


def _tiny_config(**rotation):
    return FSNetConfig(preset="tiny", n_points=128, head_points=64,
                       encoder=dataclasses.replace(preset_config("cpu").encoder, surface_channels=8,
                                                   channels=(8, 16, 16, 32)),
                       heads=HeadsConfig(seg_channels=(16,), rec_channels=(16,), rot_point_channels=(32, 16),
                                         rot_global_channels=(16,), residual_point_channels=(16, 32),
                                         residual_global_channels=(16,), dropout=0.0),
                       rotation=RotationConfig(**rotation))


@pytest.mark.parametrize("rotation,backend", [({"name": "fvr"}, "native"),
                                              ({"name": "corners", "decoupled": False}, "native"),
                                              ({"name": "fvr"}, "torch")])  # torch: the CUDA code path
def test_fast_network_matches_reference_outputs_and_gradients(rotation, backend, monkeypatch):
    """The same weights through the fused path and the materialising baseline: same function."""
    monkeypatch.setattr(FSNet, "kernel_backend", lambda self, device: backend)
    torch.manual_seed(0)
    cfg = _tiny_config(**rotation)
    fast = cfg.setup("fast").double()
    ref = cfg.setup("reference").double()
    ref.load_state_dict(fast.state_dict())
    b = synthetic_batch(128, 4, seed=2)
    b = {k: v.double() if v.is_floating_point() else v for k, v in b.items()}
    outs, grads = [], []
    for model in (fast, ref):
        model.train()
        out = model(b["points"], b["category"], object_mask=b["seg"],
                    draws=random_draws(4, 128, 4, "cpu", torch.Generator().manual_seed(5)))
        loss = model.loss(out, b)["total"]
        model.zero_grad()
        loss.backward()
        outs.append(out)
        grads.append({n: p.grad.clone() for n, p in model.named_parameters()})
    for name in ("seg_logits", "reconstruction", "rotation_raw", "rotation", "translation_m", "size_m"):
        assert_close(getattr(outs[0], name).detach(), getattr(outs[1], name).detach(), atol=1e-9, what=name)
    assert grads[0].keys() == grads[1].keys()
    for n in grads[0]:
        scale = grads[1][n].abs().max().item()
        assert_close(grads[0][n], grads[1][n], atol=1e-9 * max(1.0, scale), what=n)
    assert any(g.abs().max() > 0 for n, g in grads[0].items() if n.endswith("directions"))


def test_selection_prefers_marked_points_and_falls_back():
    g = torch.Generator().manual_seed(0)
    points = torch.randn(3, 50, 3, generator=g)
    mask = torch.zeros(3, 50, dtype=torch.bool)
    mask[0, :30] = True  # plenty
    mask[1, :5] = True  # fewer than head points: cycled, no repeats before all are used
    score = torch.randn(3, 50, generator=g)  # sample 2: nothing marked
    sel = select_object_points(points, mask, score, num=20, min_points=4, draws=torch.rand(3, 50, generator=g))
    assert sel.index.shape == (3, 20)
    assert mask[0, sel.index[0]].all() and len(set(sel.index[0].tolist())) == 20
    assert set(sel.index[1].tolist()) == set(range(5)) and mask[1, sel.index[1]].all()
    assert sel.fallback.tolist() == [False, False, True]
    assert set(sel.index[2].tolist()) == set(score[2].topk(4).indices.tolist())  # the most object-like
    assert_close(sel.centre[1], points[1, :5].mean(0), atol=1e-6)  # the set's mean, not the copies'
    assert sel.count.tolist() == [30, 5, 0]


def test_model_handles_an_all_background_prediction(batch):
    model = preset_config("cpu").setup().eval()
    out = model(batch["points"], batch["category"], object_mask=torch.zeros(6, 512, dtype=torch.bool))
    assert out.fallback.all() and torch.isfinite(out.translation_m).all()


def test_eval_is_deterministic_and_train_draws_fresh(batch):
    model = preset_config("cpu").setup().eval()
    a = model(batch["points"], batch["category"])
    b = model(batch["points"], batch["category"])
    assert torch.equal(a.rotation_raw, b.rotation_raw) and torch.equal(a.translation_m, b.translation_m)
    model.train()
    c = model(batch["points"], batch["category"], object_mask=batch["seg"])
    d = model(batch["points"], batch["category"], object_mask=batch["seg"])
    assert not torch.equal(c.object_index, d.object_index)


def test_too_few_points_are_refused():
    model = preset_config("cpu").setup()
    with pytest.raises(ValueError, match="too few"):
        model(torch.randn(1, 20, 3), torch.zeros(1, dtype=torch.long))


def test_chamfer_distance_against_brute_force():
    g = torch.Generator().manual_seed(0)
    pred = torch.randn(2, 7, 3, generator=g, dtype=torch.float64)
    target = torch.randn(2, 9, 3, generator=g, dtype=torch.float64)
    mask = torch.ones(2, 9, dtype=torch.bool)
    mask[1, 4:] = False
    pred.requires_grad_()
    dist, has = chamfer_distance(pred, target, mask)
    brute = []
    for b in range(2):
        t = target[b][mask[b]]
        d = ((pred[b][:, None] - t[None]) ** 2).sum(-1)
        brute.append(d.min(1).values.mean() + d.min(0).values.mean())
        assert_close(dist[b].detach(), brute[b].detach(), atol=1e-12)
    assert has.all()
    weight = torch.tensor([0.3, 1.7], dtype=torch.float64)
    (grad,) = torch.autograd.grad((dist * weight).sum(), pred)
    (grad_brute,) = torch.autograd.grad((torch.stack(brute) * weight).sum(), pred)
    assert_close(grad, grad_brute, atol=1e-12, what="d/dpred")
    empty, has = chamfer_distance(pred, target, torch.zeros(2, 9, dtype=torch.bool))
    assert (empty == 0).all() and not has.any()


def test_loss_terms_and_weights(batch):
    torch.manual_seed(0)
    cfg = preset_config("cpu")
    model = cfg.setup()
    out = model(batch["points"], batch["category"], object_mask=batch["seg"])
    terms = model.loss(out, batch)
    assert set(terms) == {"seg", "rec", "rot", "trans", "size", "total"}
    lc = cfg.loss
    expected = sum(getattr(lc, k) * terms[k] for k in ("seg", "rec", "rot", "trans", "size"))
    assert_close(terms["total"].detach(), expected.detach(), atol=1e-4)
    assert all(torch.isfinite(v) and v.ndim == 0 for v in terms.values())
    # The residual terms compare against the labels exactly: a perfect prediction scores 0.
    perfect = dataclasses.replace(out, translation_residual=(batch["translation_m"] - out.centre_m) / lc.length_unit_m,
                                  size_residual=(batch["size_m"] - model.mean_size_m[batch["category"]])
                                  / lc.length_unit_m)
    zero = model.loss(perfect, batch)
    assert zero["trans"].item() < 1e-6 and zero["size"].item() < 1e-6
    smooth = dataclasses.replace(cfg, loss=dataclasses.replace(lc, rotation_loss="smooth_l1")).setup()
    smooth.load_state_dict(model.state_dict())
    assert smooth.loss(out, batch)["rot"] < terms["rot"]  # smooth L1 (beta 1) < squared error for these errors
    with pytest.raises(KeyError, match="symmetric"):
        model.loss(out, {k: v for k, v in batch.items() if k != "symmetric"})


@pytest.fixture
def one_thread():
    # Batch 6 gains little from a second thread, and two threads on a 2-core machine shared with
    # other work stall on the busy core (docs/model.md): one thread keeps this test ~10 s anywhere.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.slow
def test_overfits_a_tiny_fixed_set(one_thread):
    """120 Adam steps on 6 fixed synthetic crops (one per category): the loss falls at least 10x."""
    torch.manual_seed(0)
    cfg = preset_config("cpu")
    model = cfg.setup()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    b = synthetic_batch(cfg.n_points, 6, seed=1)

    def evaluate():
        model.eval()
        with torch.no_grad():
            out = model(b["points"], b["category"], reconstruct=True)
            terms = model.loss(out, b)
        model.train()
        return out, terms

    _, before = evaluate()
    for _ in range(120):
        out = model(b["points"], b["category"], object_mask=b["seg"])
        loss = model.loss(out, b)["total"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    out, after = evaluate()
    assert after["total"] < before["total"] / 10, (before, after)
    for term in ("seg", "rec", "rot", "trans"):
        assert after[term] < before[term] / 3, term
    err = rotation_error_deg(out.rotation.double().numpy(), b["rotation"].double().numpy(), b["symmetric"].numpy())
    assert np.mean(err) < 30.0, err  # from ~120 degrees at random init


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_fast_matches_reference_and_trains():
    """On CUDA the fast path (torch kernels) matches the reference, and a training step runs."""
    device = torch.device("cuda")
    torch.manual_seed(0)
    cfg = _tiny_config()
    fast = cfg.setup("fast").double().to(device)
    ref = cfg.setup("reference").double().to(device)
    ref.load_state_dict(fast.state_dict())
    assert fast.kernel_backend(device) == "torch"
    b = {k: (v.double() if v.is_floating_point() else v).to(device) for k, v in synthetic_batch(128, 4, 2).items()}
    outs = []
    for model in (fast, ref):
        out = model(b["points"], b["category"], object_mask=b["seg"],
                    draws=random_draws(4, 128, 4, device, torch.Generator(device=device).manual_seed(5)))
        model.loss(out, b)["total"].backward()
        outs.append(out)
    assert_close(outs[0].rotation_raw.detach().cpu(), outs[1].rotation_raw.detach().cpu(), atol=1e-9)
    for (n, p), (_, q) in zip(fast.named_parameters(), ref.named_parameters(), strict=True):
        assert_close(p.grad.cpu(), q.grad.cpu(), atol=1e-9 * max(1.0, q.grad.abs().max().item()), what=n)
    eval_out = fast.eval()(b["points"], b["category"])
    assert eval_out.rotation.device.type == "cuda" and torch.isfinite(eval_out.translation_m).all()
