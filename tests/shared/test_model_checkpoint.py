"""Model checkpoints: safetensors + JSON round trip, preset refusal, malformed files and weights, config JSON
with its types and bounds."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from safetensors.torch import load_file, save_file

from fsnet.shared.model import (
    EncoderConfig,
    FSNet,
    FSNetConfig,
    LossConfig,
    ModelCheckpointError,
    PresetMismatchError,
    RotationConfig,
    build_model,
    load_model,
    model_json,
    preset_config,
    representation_forms,
    save_model,
)
from fsnet.shared.model.checkpoint import check_tensors
from fsnet.shared.model.synthetic import synthetic_batch


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.manual_seed(0)
    cfg = preset_config("cpu", rotation=RotationConfig(name="fvr", theta_r_deg=30.0, length_g=10.0, length_r=10.0))
    model = cfg.setup()
    b = synthetic_batch(cfg.n_points, 4, seed=0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(2):  # move weights and BN statistics away from their initial values
        loss = model.loss(model(b["points"], b["category"], object_mask=b["seg"]), b)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    directory = save_model(tmp_path_factory.mktemp("ckpt") / "model", model, step=2, run="test")
    return model.eval(), directory, b


def test_round_trip_restores_the_same_network(trained):
    model, directory, b = trained
    assert sorted(p.name for p in directory.iterdir()) == ["model.json", "model.safetensors"]
    loaded = load_model(directory, expected_preset="cpu")
    assert not loaded.training
    assert loaded.config == model.config  # the typed config, every nested field
    state, loaded_state = model.state_dict(), loaded.state_dict()
    assert state.keys() == loaded_state.keys()
    assert all(torch.equal(state[k], loaded_state[k]) for k in state)
    a = model(b["points"], b["category"])
    c = loaded(b["points"], b["category"])
    assert torch.equal(a.rotation, c.rotation) and torch.equal(a.translation_m, c.translation_m)
    also = load_model(directory / "model.safetensors")  # the weights file path works too
    assert also.config == model.config


def test_json_describes_the_model(trained):
    _, directory, _ = trained
    description = json.loads((directory / "model.json").read_text())
    assert description["format"] == "fsnet-model" and description["preset"] == "cpu"
    assert description["representation"]["theta_r_deg"] == 30.0 and description["representation"]["name"] == "fvr"
    assert description["categories"][0] == "bottle" and description["mean_size_m"]["mug"] == [0.146, 0.083, 0.114]
    assert description["metadata"] == {"step": 2, "run": "test"}
    assert FSNetConfig.from_dict(description["config"]) == preset_config(
        "cpu", rotation=RotationConfig(name="fvr", theta_r_deg=30.0, length_g=10.0, length_r=10.0))


def test_another_preset_is_refused_with_a_clear_message(trained):
    _, directory, _ = trained
    with pytest.raises(PresetMismatchError, match="holds a 'cpu' model, not 'paper'"):
        load_model(directory, expected_preset="paper")


def test_weights_that_do_not_fit_are_refused(trained, tmp_path):
    model, directory, _ = trained
    state = load_file(str(directory / "model.safetensors"))
    description = json.loads((directory / "model.json").read_text())
    wrong = dict(state)
    wrong["encoder.conv1.weight"] = torch.zeros(3, 3)
    with pytest.raises(ModelCheckpointError, match=r"do not fit .* tensor 'encoder.conv1.weight' is F32 \[3, 3\] in "
                                                   r"the weights, F32 \[32, 256\] in the network"):
        build_model(description, wrong)
    missing = {k: v for k, v in state.items() if not k.startswith("rotation_head")}
    with pytest.raises(ModelCheckpointError, match="do not fit .* tensor 'rotation_head.decoders.0.points.first."
                                                   r"weight' \(F32 \[256, 326\]\) is missing"):
        build_model(description, missing)
    with pytest.raises(ModelCheckpointError, match=r"tensor 'extra' is not the network's \(1 such\)"):
        build_model(description, {**state, "extra": torch.zeros(1)})
    # A JSON that describes another network than the weights (here: another representation).
    other = dict(description, config=preset_config("cpu", rotation=RotationConfig(name="quaternion")).to_dict())
    with pytest.raises(ModelCheckpointError):
        build_model(other, state)


def test_malformed_checkpoints_are_refused(tmp_path, trained):
    _, directory, _ = trained
    with pytest.raises(ModelCheckpointError, match="not a model checkpoint"):
        load_model(tmp_path)
    bad = tmp_path / "bad"
    bad.mkdir()
    save_file({"x": torch.zeros(1)}, str(bad / "model.safetensors"))
    (bad / "model.json").write_text("{not json")
    with pytest.raises(ModelCheckpointError, match="not valid JSON"):
        load_model(bad)
    (bad / "model.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(ModelCheckpointError, match="not an fsnet-model"):
        load_model(bad)
    description = json.loads((directory / "model.json").read_text())
    description["config"]["encoder"]["colour"] = 3
    (bad / "model.json").write_text(json.dumps(description))
    with pytest.raises(ModelCheckpointError, match="unknown field"):
        load_model(bad)


def test_weights_whose_header_does_not_fit_are_refused_before_they_are_read(trained, tmp_path):
    _, directory, _ = trained
    state = load_file(str(directory / "model.safetensors"))
    state["residual_head.out.weight"] = torch.zeros(6, 64, dtype=torch.float64)
    bad = tmp_path / "bad"
    bad.mkdir()
    save_file(state, str(bad / "model.safetensors"))
    (bad / "model.json").write_text((directory / "model.json").read_text())
    with pytest.raises(ModelCheckpointError, match=r"'residual_head.out.weight' is F64 \[6, 64\] in the weights"):
        load_model(bad)
    (bad / "model.safetensors").write_bytes(b"\x10" + bytes(7) + b"not a header")
    with pytest.raises(ModelCheckpointError, match="not a valid safetensors file"):
        load_model(bad)


@pytest.mark.parametrize("name, decoupled", representation_forms())
def test_the_tensors_are_known_without_building_the_network(name, decoupled):
    """check_tensors builds on the meta device: its shapes are those of the real network, every variant."""
    for kind, residual in [("3dgc", True), ("pointnet", False)]:
        cfg = preset_config("cpu", rotation=RotationConfig(name=name, decoupled=decoupled))
        cfg = dataclasses.replace(cfg, encoder=dataclasses.replace(cfg.encoder, kind=kind),
                                  heads=dataclasses.replace(cfg.heads, residual=residual))
        real = FSNet(cfg).state_dict()
        check_tensors(cfg, {k: (tuple(v.shape), "F32" if v.is_floating_point() else "I64") for k, v in real.items()})


def test_a_config_over_the_size_limit_is_refused_without_building_it():
    huge = dataclasses.replace(preset_config("paper"), encoder=EncoderConfig(surface_channels=4096,
                                                                             channels=(4096,) * 4, supports=64))
    with pytest.raises(ModelCheckpointError, match=r"network of \d+ bytes of weights, over the 1073741824-byte"):
        check_tensors(huge, {})


@pytest.mark.parametrize("path, value, message", [
    ("n_points", "512", "n_points: expected int, got str"),
    ("n_points", 10**9, r"FSNetConfig\.n_points must be in \[1, 16384\], got 1000000000"),
    ("head_points", False, "head_points: expected int, got bool"),
    ("min_segmented_points", 0, r"FSNetConfig\.min_segmented_points must be in \[1, 16384\], got 0"),
    ("eval_seed", -1, r"FSNetConfig\.eval_seed must be in \[0, 9223372036854775807\], got -1"),
    ("preset", "p" * 65, "preset must have 1 to 64 characters"),
    ("encoder.channels", [32, 64, 64], "encoder.channels: expected 4 values, got 3"),
    ("encoder.channels", [32, 64, 0, 128], r"encoder: EncoderConfig\.channels must be in \[1, 4096\], got \(32, 64, 0"),
    ("encoder.supports", 65, r"encoder: EncoderConfig\.supports must be in \[1, 64\], got 65"),
    ("encoder.neighbours", 0, r"EncoderConfig\.neighbours must be in \[1, 255\], got 0"),
    ("encoder.pool_neighbours", 11, r"EncoderConfig\.pool_neighbours must be in \[1, neighbours=10\], got 11"),
    ("encoder.kind", "dgcnn", "encoder.kind: 'dgcnn' is not one of"),
    ("heads.residual_point_channels", [], r"HeadsConfig\.residual_point_channels must have 1 to 8 layers, got 0"),
    ("heads.seg_channels", [4097], r"heads: HeadsConfig\.seg_channels must be in \[1, 4096\], got \(4097,\)"),
    ("heads.dropout", 1.0, r"HeadsConfig\.dropout must be in \[0, 1\), got 1\.0"),
    ("heads.residual", 1, "heads.residual: expected bool, got int"),
    ("rotation.corner_half_extent", 0.0, r"rotation: RotationConfig\.corner_half_extent must be > 0, got 0\.0"),
    ("rotation.theta_r_deg", float("nan"), r"RotationConfig\.theta_r_deg must be finite, got nan"),
    ("loss.seg", -1.0, r"loss: LossConfig\.seg must be >= 0, got -1\.0"),
    ("loss.length_unit_m", float("inf"), r"LossConfig\.length_unit_m must be finite, got inf"),
    ("loss.rotation_loss", "l1", "loss.rotation_loss: 'l1' is not one of"),
    ("categories", [], r"categories: 1 to 64 needed, got 0"),
    ("mean_size_m", [[0.1, 0.1, -0.1]] * 6, "mean_size_m: every extent must be a positive finite number"),
    ("mean_size_m", [[0.1, 0.1]] * 6, r"mean_size_m\[0\]: expected 3 values, got 2"),
])
def test_config_values_of_another_type_or_out_of_bounds_are_refused_naming_the_field(path, value, message):
    data = preset_config("cpu").to_dict()
    *parts, leaf = path.split(".")
    target = data
    for part in parts:
        target = target[part]
    target[leaf] = value
    with pytest.raises(ValueError, match=message):
        FSNetConfig.from_dict(data)


def test_checkpoint_is_not_a_pickle(trained):
    _, directory, _ = trained
    head = (directory / "model.safetensors").read_bytes()[:16]
    assert not head.startswith(b"\x80") and not head.startswith(b"PK")  # neither pickle nor torch zip


def test_config_json_round_trip_and_validation():
    for name in ("cpu", "paper"):
        cfg = preset_config(name)
        assert FSNetConfig.from_json(cfg.to_json()) == cfg
    custom = dataclasses.replace(preset_config("cpu"), rotation=RotationConfig(name="euler", decoupled=False))
    assert FSNetConfig.from_json(custom.to_json()).rotation.name == "euler"
    with pytest.raises(ValueError, match="format_version"):
        FSNetConfig.from_dict({**preset_config("cpu").to_dict(), "format_version": 99})
    with pytest.raises(ValueError, match=r"FSNetConfig\.n_points=20 is too few for encoder\.neighbours=10"):
        FSNetConfig(n_points=20)
    with pytest.raises(ValueError, match=r"LossConfig\.rotation_loss must be one of \('mse', 'smooth_l1'\)"):
        LossConfig(rotation_loss="l1")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"EncoderConfig\.kind must be one of \('3dgc', 'pointnet'\)"):
        EncoderConfig(kind="dgcnn")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown preset"):
        preset_config("gpu")


def test_model_json_is_json_serialisable(trained):
    model, _, _ = trained
    json.dumps(model_json(model, step=1))
