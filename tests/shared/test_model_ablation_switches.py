"""The model's ablation switches: a plain PointNet encoder instead of 3DGC, and no residual network."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from fsnet.shared.model import FSNetConfig, preset_config

BASE = preset_config("cpu")
POINTNET = dataclasses.replace(BASE, encoder=dataclasses.replace(BASE.encoder, kind="pointnet"))
NO_RESIDUAL = dataclasses.replace(BASE, heads=dataclasses.replace(BASE.heads, residual=False))


def _batch(seed: int = 0, b: int = 3) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    points = torch.randn(b, BASE.n_points, 3, generator=g) * 0.04 + torch.tensor([0.05, -0.02, 0.8])
    seg = (points[..., 2] < 0.8).long()
    q = torch.linalg.qr(torch.randn(b, 3, 3, generator=g)).Q
    rotation = q * torch.linalg.det(q)[:, None, None]
    return {"points": points, "category": torch.tensor([1, 2, 4][:b]), "seg": seg, "rotation": rotation,
            "translation_m": points.mean(1), "size_m": torch.full((b, 3), 0.12),
            "symmetric": torch.tensor([True, False, False][:b])}


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_without_residual_the_pose_is_the_segmented_centre_and_the_category_mean_size():
    model = NO_RESIDUAL.setup().eval()
    assert model.residual_head is None and not any(k.startswith("residual_head.") for k in model.state_dict())
    batch = _batch()
    with torch.no_grad():
        out = model(batch["points"], batch["category"], object_mask=batch["seg"])
    assert torch.equal(out.translation_m, out.centre_m)
    mean = torch.tensor(NO_RESIDUAL.mean_size_m, dtype=torch.float32)[batch["category"]]
    assert torch.equal(out.size_m, mean)
    # The object centre is the mean of the points the heads used (the ground-truth object points here).
    expected = torch.stack([batch["points"][i][batch["seg"][i] == 1].mean(0) for i in range(3)])
    torch.testing.assert_close(out.centre_m, expected, atol=2e-3, rtol=0)  # head points are a subsample
    # Training still works; translation and size terms carry no gradient.
    model.train()
    out = model(batch["points"], batch["category"], object_mask=batch["seg"])
    terms = model.loss(out, batch)
    assert not terms["trans"].requires_grad and not terms["size"].requires_grad
    terms["total"].backward()
    assert model.rotation_head.decoders[0].out.weight.grad.abs().sum() > 0


def test_the_residual_network_is_what_moves_translation_off_the_centre():
    model = BASE.setup().eval()
    batch = _batch()
    with torch.no_grad():
        out = model(batch["points"], batch["category"], object_mask=batch["seg"])
    assert not torch.equal(out.translation_m, out.centre_m)


def test_pointnet_encoder_has_no_graph_layers_and_its_fast_path_equals_the_reference():
    fast = POINTNET.setup("fast").eval()
    keys = list(fast.state_dict())
    assert any(k.startswith("encoder.layers.") for k in keys)
    assert not any(k.startswith(("encoder.surface", "encoder.conv")) for k in keys)
    reference = POINTNET.setup("reference").eval()
    reference.load_state_dict(fast.state_dict())
    batch = _batch(1)
    with torch.no_grad():
        a = fast(batch["points"], batch["category"])
        b = reference(batch["points"], batch["category"])
    torch.testing.assert_close(a.seg_logits, b.seg_logits, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(a.rotation_raw, b.rotation_raw, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(a.translation_m, b.translation_m, atol=1e-5, rtol=0)


def test_3dgc_ignores_a_uniform_scale_of_the_crop_and_pointnet_does_not():
    """3DGC sees directions and neighbour graphs; a PointNet sees coordinates: the switch changes what is learnt."""
    points = _batch(2)["points"]
    centred = points - points.mean(1, keepdim=True)
    results = {}
    for name, config in (("3dgc", BASE), ("pointnet", POINTNET)):
        model = config.setup().eval()
        feats = []
        for scale in (1.0, 1.7):
            with torch.no_grad():  # eval mode: both scales get the same (seeded) pooling draws
                out = model(centred * scale + torch.tensor([0.0, 0.0, 0.8]), torch.tensor([0, 1, 2]))
            feats.append(out.rotation_raw)
        results[name] = (feats[0] - feats[1]).abs().max().item()
    assert results["3dgc"] < 1e-3 and results["pointnet"] > 1e-2, results


def test_the_switches_round_trip_through_json_and_older_configs_get_the_defaults():
    for config in (POINTNET, NO_RESIDUAL):
        assert FSNetConfig.from_json(config.to_json()) == config
    old = json.loads(BASE.to_json())
    del old["encoder"]["kind"], old["heads"]["residual"]
    restored = FSNetConfig.from_dict(old)
    assert restored.encoder.kind == "3dgc" and restored.heads.residual is True
    with pytest.raises(ValueError, match=r"EncoderConfig\.kind must be one of \('3dgc', 'pointnet'\), got 'dgcnn'"):
        dataclasses.replace(BASE, encoder=dataclasses.replace(BASE.encoder, kind="dgcnn"))
