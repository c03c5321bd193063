"""Typed configs (shared/config.py): every config round-trips through JSON, bad files are refused by field."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from fsnet.shared.augment.rigid import RigidPerturbConfig
from fsnet.shared.config import Config
from fsnet.shared.data import CropConfig
from fsnet.shared.data.samples import SampleConfig
from fsnet.shared.model import preset_config
from fsnet.shared.model.checkpoint import config_from_json
from fsnet.shared.model.config import FSNetConfig
from fsnet.shared.train.config import OptimConfig, TrainConfig
from fsnet.shared.train.presets import TRAIN_PRESETS

DEFAULT_MODEL_JSON = Path(__file__).resolve().parents[2] / "models" / "default" / "model.json"


def all_config_classes() -> list[type]:
    found, todo = [], list(Config.__subclasses__())
    while todo:
        cls = todo.pop()
        found.append(cls)
        todo.extend(cls.__subclasses__())
    return found


def changed_train_config() -> TrainConfig:
    """A TrainConfig with a field changed at every level of nesting."""
    base = TrainConfig()
    sample = dataclasses.replace(base.sample, crop=CropConfig(n_points=64, radius_scale=1.5),
                                 jitter=dataclasses.replace(base.sample.jitter, scale_range=(0.8, 1.0)),
                                 min_labelled_object_points=20)
    augment = dataclasses.replace(base.augment, rigid=RigidPerturbConfig(pivot="object", max_shift_m=(0, 0.1, 0.2)),
                                  deform=dataclasses.replace(base.augment.deform, probability=0.5))
    return dataclasses.replace(base, steps=7, device="cpu", bf16=True, stream_timeout_s=2.5,
                               optim=OptimConfig(lr=3e-4, betas=(0.8, 0.9)), sample=sample, augment=augment)


@pytest.mark.parametrize("cls", all_config_classes(), ids=lambda c: c.__name__)
def test_every_config_class_round_trips_through_json(cls):
    config = cls()
    assert cls.from_json(config.to_json()) == config


@pytest.mark.parametrize("config", [changed_train_config(), *TRAIN_PRESETS.values()])
def test_a_train_config_loads_back_equal_from_its_file(tmp_path, config):
    path = tmp_path / "train_config.json"
    path.write_text(config.to_json())
    loaded = TrainConfig.load(path)
    assert loaded == config
    assert isinstance(loaded.sample.crop, CropConfig) and isinstance(loaded.augment.rigid.max_shift_m, tuple)


def test_the_model_config_uses_the_same_loader():
    config = FSNetConfig(n_points=512, head_points=256)
    assert FSNetConfig.from_json(config.to_json()) == config
    assert config.to_dict()["format_version"] == 1 and config.to_dict()["n_points"] == 512


def test_the_shipped_model_json_loads_and_agrees_with_its_crop():
    """models/default/model.json predates the renames (num_points, min_object_points) and is not rewritten."""
    shipped = json.loads(DEFAULT_MODEL_JSON.read_text())
    config = config_from_json(shipped, expected_preset=shipped["preset"], source=str(DEFAULT_MODEL_JSON))
    assert config == preset_config(shipped["preset"])
    assert CropConfig.from_dict(shipped["metadata"]["crop"]).n_points == config.n_points


def test_a_model_json_with_the_former_names_loads_to_the_same_config():
    config = dataclasses.replace(preset_config("cpu"), n_points=384, min_segmented_points=24)
    old = config.to_dict()
    old["num_points"], old["min_object_points"] = old.pop("n_points"), old.pop("min_segmented_points")
    assert FSNetConfig.from_dict(old) == config
    assert FSNetConfig.from_json(json.dumps(old)) == config
    old["num_points"] = 0
    with pytest.raises(ValueError, match=r"FSNetConfig\.n_points must be in \[1, 16384\], got 0"):
        FSNetConfig.from_dict(old)


@pytest.mark.parametrize("data, message", [
    ({"sample": {"crop": {"n_points": 0}}}, r"sample\.crop: CropConfig\.n_points must be >= 1, got 0"),
    ({"sample": {"crop": {"centre_fraction": 1.5}}}, r"CropConfig\.centre_fraction must be in \(0, 1\], got 1\.5"),
    ({"augment": {"rigid": {"max_shift_m": [0.1, -0.1, 0]}}},
     r"augment\.rigid: RigidPerturbConfig\.max_shift_m must be >= 0, got \(0\.1, -0\.1, 0\.0\)"),
    ({"augment": {"rigid": {"pivot": "world"}}}, r"augment\.rigid\.pivot: 'world' is not one of"),
    ({"sample": {"jitter": {"scale_range": [1.2, 0.9]}}}, r"scale_range must have low <= high"),
    ({"optim": {"lr": float("nan")}}, r"OptimConfig\.lr must be finite"),
    ({"steps": "10"}, r"steps: expected int, got str"),
    ({"steps": True}, r"steps: expected int, got bool"),
    ({"optim": {"betas": [0.9]}}, r"optim\.betas: expected 2 values, got 1"),
    ({"augment": {"deform": {"rules": {"mug": {"taper_min": 0}}}}},
     r"augment\.deform\.rules\.mug: CageRule\.taper_min must be in \(0, 1\]"),
    ({"sample": {"crop": {"n_point": 5}}}, r"sample\.crop: unknown field\(s\) \['n_point'\]"),
    ({"optim": [1]}, r"optim: expected a JSON object, got list"),
])
def test_a_bad_value_or_key_is_refused_naming_the_field(data, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig.from_dict(data)


def test_construction_checks_the_declared_ranges():
    with pytest.raises(ValueError, match=r"TrainConfig\.keep_last must be >= 1, got 0"):
        TrainConfig(keep_last=0)
    with pytest.raises(ValueError, match=r"RigidPerturbConfig\.pivot must be one of \('camera', 'object'\)"):
        RigidPerturbConfig(pivot="world")


def test_a_renamed_field_still_reads_files_with_its_former_name(tmp_path):
    old = TrainConfig().to_dict()
    old["sample"]["min_object_points"] = old["sample"].pop("min_labelled_object_points") + 5
    path = tmp_path / "train_config.json"
    path.write_text(json.dumps(old))
    assert TrainConfig.load(path).sample == SampleConfig(min_labelled_object_points=15)
    path.write_text(json.dumps({"steps": 0}))
    with pytest.raises(ValueError, match=f"{path}: TrainConfig.steps must be >= 1, got 0"):
        TrainConfig.load(path)


def test_a_field_under_both_its_former_and_its_current_name_is_refused():
    both = {**SampleConfig().to_dict(), "min_object_points": 3}
    with pytest.raises(ValueError, match="former and its current name: min_object_points/min_labelled_object_points"):
        SampleConfig.from_dict(both)
