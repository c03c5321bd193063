"""The rotation representation registry: a representation registered here, in the test only, is built
from a JSON config, trained one step, saved and loaded, and round-trips rotations; registering it is
the only step (docs/model.md, "Adding a rotation representation")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from fsnet.shared.geometry import rotations as npr
from fsnet.shared.model import (
    REPRESENTATIONS,
    FSNetConfig,
    HeadsConfig,
    RotationRepresentation,
    load_model,
    make_representation,
    preset_config,
    register_representation,
    representation_forms,
    save_model,
)
from fsnet.shared.model.rotation_ops import nearest_rotation, symmetric_canonical_rotation
from fsnet.shared.model.synthetic import synthetic_batch

SYMMETRIC = torch.tensor([True, True, False, True, False, False])  # bottle bowl camera can laptop mug


@pytest.fixture
def columns():
    """A toy: the three columns of R, one decoder each when decoupled, projected back with SVD."""

    @register_representation
    class ColumnRotation(RotationRepresentation):
        name, label = "toy_columns", "Columns"
        joint_groups, decoupled_groups = (9,), (3, 3, 3)

        def encode(self, rotation, category, symmetric):
            symmetric = self.sample_symmetric(category, symmetric)
            canonical = torch.where(symmetric[:, None, None], symmetric_canonical_rotation(rotation), rotation)
            target = canonical.transpose(-1, -2).reshape(-1, 9)
            return target, torch.ones_like(target, dtype=torch.bool)

        def decode(self, raw, category):
            return nearest_rotation(raw.view(-1, 3, 3).transpose(-1, -2))

    yield ColumnRotation
    del REPRESENTATIONS[ColumnRotation.name]


def _tiny_json(decoupled: bool) -> dict:
    """A small network's model.json config, naming the toy as the JSON of a checkpoint would."""
    cfg = FSNetConfig(preset="tiny", n_points=128, head_points=64,
                      encoder=dataclasses.replace(preset_config("cpu").encoder, surface_channels=8,
                                                  channels=(8, 16, 16, 32)),
                      heads=HeadsConfig(seg_channels=(16,), rec_channels=(16,), rot_point_channels=(16,),
                                        rot_global_channels=(16,), residual_point_channels=(16,),
                                        residual_global_channels=(16,), dropout=0.0))
    data = cfg.to_dict()
    data["rotation"].update(name="toy_columns", decoupled=decoupled)
    return data


def test_a_registered_representation_is_known_everywhere_representations_are_listed(columns):
    assert [f for f in representation_forms() if f[0] == "toy_columns"] == [("toy_columns", True),
                                                                            ("toy_columns", False)]
    config = FSNetConfig.from_dict(_tiny_json(decoupled=True))
    assert FSNetConfig.from_json(config.to_json()) == config
    with pytest.raises(ValueError, match="already registered"):
        register_representation(columns)


def test_an_unregistered_name_is_refused_by_the_json_config():
    with pytest.raises(ValueError, match="rotation.name: 'toy_columns' is not one of"):
        FSNetConfig.from_dict(_tiny_json(decoupled=False))


@pytest.mark.parametrize("decoupled", [True, False])
def test_a_registered_representation_round_trips_rotations(columns, decoupled):
    config = FSNetConfig.from_dict(_tiny_json(decoupled)).rotation
    rep = make_representation(config, SYMMETRIC)
    assert rep.groups == ((3, 3, 3) if decoupled else (9,))
    R = torch.from_numpy(npr.random_rotations(100, np.random.default_rng(0)))
    category = torch.tensor([2, 4, 5]).repeat(34)[:100]  # asymmetric categories
    target, mask = rep.encode(R, category, torch.zeros(100, dtype=torch.bool))
    assert target.shape == (100, 9) and mask.all()
    decoded = rep.decode(target, category)
    assert npr.is_rotation_matrix(decoded.numpy(), atol=1e-9)
    assert np.max(npr.geodesic_angle_deg(decoded.numpy(), R.numpy())) < 1e-5


def test_a_registered_representation_trains_saves_and_loads(columns, tmp_path):
    torch.manual_seed(0)
    model = FSNetConfig.from_dict(_tiny_json(decoupled=True)).setup().train()
    assert isinstance(model.representation, columns) and len(model.rotation_head.decoders) == 3
    batch = synthetic_batch(128, 4, seed=1)
    out = model(batch["points"], batch["category"], object_mask=batch["seg"])
    assert out.rotation_raw.shape == (4, 9) and out.green_vector is None
    assert npr.is_rotation_matrix(out.rotation.double().detach().numpy(), atol=1e-5)
    losses = model.loss(out, batch)
    assert torch.isfinite(losses["rot"]) and losses["rot"] > 0
    losses["total"].backward()
    for decoder in model.rotation_head.decoders:
        assert decoder.out.weight.grad.abs().max() > 0
    loaded = load_model(save_model(tmp_path / "model", model, step=1))
    model.eval()
    with torch.inference_mode():
        a, b = model(batch["points"], batch["category"]), loaded(batch["points"], batch["category"])
    assert loaded.config.rotation.name == "toy_columns"
    assert torch.equal(a.rotation, b.rotation)
