"""Hostile models (issue 12, findings 6 and 8): a ``model.json`` that asks for a huge network, has wrong
types or values, or a crop that is no crop, and weights that are not the network's tensors. Each is
refused at load with an error naming what is wrong, before the network is allocated (resident memory
stays flat), and the model already served keeps serving; an edit of ``model.json`` alone is reloaded.

Every checkpoint is a copy of the shipped model (models/default), loaded by the real FS-Net factory;
the crop and reload tests run a real server (uvicorn on a free port) that watches the copy.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch
from safetensors.torch import load_file, save_file

from fsnet.shared.data import CropConfig
from fsnet.shared.inference import ModelIdentity, ModelLoadError, fsnet_factory, load_checkpoint_model
from fsnet.shared.inference.checkpoints import MAX_MODEL_JSON_BYTES, build_model
from fsnet.shared.messages.model import MAX_WEIGHTS_BYTES
from fsnet.shared.train.checkpoint import MODEL_JSON, MODEL_WEIGHTS, TRAIN_STATE
from tests.services.test_infer_support import infer_settings, request_dict, running_server
from tests.shared.test_inference_support import wait_for

SHIPPED = Path(__file__).resolve().parents[2] / "models" / "default"
RSS_GROWTH_MB = 200  # generous: the network of the worst case below would take 17 GB


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


def shipped_copy(folder: Path) -> Path:
    shutil.copytree(SHIPPED, folder)
    return folder


def edit_json(checkpoint: Path, edit: Callable[[dict[str, Any]], object]) -> None:
    description = json.loads((checkpoint / MODEL_JSON).read_text())
    edit(description)
    (checkpoint / MODEL_JSON).write_text(json.dumps(description))


def refused_flat(load: Callable[[], object], match: str) -> str:
    """Assert ``load()`` raises ModelLoadError matching ``match`` without resident memory growing."""
    before = rss_mb()
    with pytest.raises(ModelLoadError, match=match) as refused:
        load()
    growth = rss_mb() - before
    print(f"refused with RSS {growth:+.1f} MB: {refused.value}")
    assert growth < RSS_GROWTH_MB
    return str(refused.value)


def config(**fields: Any) -> Callable[[dict[str, Any]], None]:
    """An edit of ``config`` fields; a dotted name reaches into a part (``encoder.channels``)."""
    def edit(description: dict[str, Any]) -> None:
        for name, value in fields.items():
            *parts, leaf = name.split("__")
            target = description["config"]
            for part in parts:
                target = target[part]
            target[leaf] = value
    return edit


HOSTILE_CONFIGS = {
    # The finding: widths and supports (each within its bound) that describe a 17 GB network.
    "huge network": (config(encoder__surface_channels=4096, encoder__channels=[4096] * 4, encoder__supports=64),
                     r"network of 17\d{9} bytes of weights, over the 1073741824-byte limit"),
    # The shipped model.json says num_points, n_points' former name: the edit goes through the rename.
    "huge point count": (config(num_points=10**9), r"FSNetConfig\.n_points must be in \[1, 16384\], got 1000000000"),
    "huge width": (config(encoder__channels=[32, 64, 64, 10**6]),
                   r"encoder: EncoderConfig\.channels must be in \[1, 4096\], got \(32, 64, 64, 1000000\)"),
    "many layers": (config(heads__seg_channels=[128] * 100),
                    r"HeadsConfig\.seg_channels must have 1 to 8 layers, got 100"),
    "text for a count": (config(num_points="512"), "n_points: expected int, got str"),
    "true for a count": (config(head_points=True), "head_points: expected int, got bool"),
    "a float for a count": (config(encoder__neighbours=10.5), "encoder.neighbours: expected int, got float"),
    "a list for a part": (config(encoder=[32, 64]), "encoder: expected a JSON object, got list"),
    "a number for a list": (config(heads__rec_channels=128), "heads.rec_channels: expected a list, got int"),
    "negative width": (config(heads__rot_global_channels=[-64]),
                       r"HeadsConfig\.rot_global_channels must be in \[1, 4096\], got \(-64,\)"),
    "negative dropout": (config(heads__dropout=-0.5), r"heads: HeadsConfig\.dropout must be in \[0, 1\), got -0\.5"),
    "zero pool rate": (config(encoder__pool_rate=0), r"EncoderConfig\.pool_rate must be in \[1, 16\], got 0"),
    "not a number": (config(loss__rot=math.nan), r"loss: LossConfig\.rot must be finite, got nan"),
    "infinite length": (config(rotation__length_g=math.inf), r"RotationConfig\.length_g must be finite, got inf"),
    "unknown representation": (config(rotation__name="rodrigues"), "rotation.name: 'rodrigues' is not one of"),
    "unknown field": (config(encoder__colour=3), r"encoder: unknown field\(s\) \['colour'\]"),
    "duplicate categories": (config(categories=["mug"] * 6), "categories must be distinct"),
    # Within every bound and the size limit, but another network than the weights are.
    "another network": (config(heads__rot_point_channels=[1024, 256]),
                        r"tensor 'rotation_head.decoders.0.points.first.weight' is F32 \[256, 326\] in the "
                        r"weights, F32 \[1024, 326\] in the network"),
    "a huge model.json": (lambda d: d["metadata"].update(notes="x" * MAX_MODEL_JSON_BYTES),
                          "bytes, over the 1048576-byte limit for model.json"),
}


@pytest.mark.parametrize("edit, match", HOSTILE_CONFIGS.values(), ids=HOSTILE_CONFIGS.keys())
def test_a_hostile_model_json_is_refused_before_the_network_is_allocated(tmp_path, edit, match):
    """Finding 6: model.json is validated (types, bounds, the network's size and tensors) before anything
    is allocated from it."""
    checkpoint = shipped_copy(tmp_path / "model")
    edit_json(checkpoint, edit)
    refused_flat(lambda: load_checkpoint_model(checkpoint, fsnet_factory), match)


@pytest.mark.parametrize("edit, match", [HOSTILE_CONFIGS["huge network"], HOSTILE_CONFIGS["text for a count"],
                                         HOSTILE_CONFIGS["another network"]], ids=["huge", "type", "mismatch"])
def test_an_announced_model_json_is_refused_the_same_way(tmp_path, edit, match):
    """Finding 6: the bytes an announcement brings go through the same checks (checkpoints.build_model,
    which fetch_announced_model hands its weights and model.json to)."""
    checkpoint = shipped_copy(tmp_path / "model")
    edit_json(checkpoint, edit)
    weights, description = (checkpoint / MODEL_WEIGHTS).read_bytes(), json.loads((checkpoint / MODEL_JSON).read_text())
    identity = ModelIdentity("announced-v1", "0" * 64, "fsnet/models/default/weights")
    refused_flat(lambda: build_model(weights, description, identity, fsnet_factory), match)


def rewrite_state(edit: Callable[[dict[str, torch.Tensor]], object]) -> Callable[[Path], None]:
    def damage(weights: Path) -> None:
        state = load_file(str(weights))
        edit(state)
        save_file(state, str(weights))
    return damage


def header_claiming_10_gib(weights: Path) -> None:
    """The real file with one tensor's header shape made 10 GiB (the data stays as it is)."""
    data = weights.read_bytes()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    header["encoder.conv1.weight"]["shape"] = [5 * 2**27, 4]  # 10 GiB of F32
    text = json.dumps(header).encode()
    weights.write_bytes(struct.pack("<Q", len(text)) + text + data[8 + n:])


def over_the_size_limit(weights: Path) -> None:
    os.truncate(weights, MAX_WEIGHTS_BYTES + 1)  # sparse: costs no disk


HOSTILE_WEIGHTS = {
    "an extra tensor": (rewrite_state(lambda s: s.update(backdoor=torch.zeros(4))),
                        r"tensor 'backdoor' is not the network's \(1 such\)"),
    "a missing tensor": (rewrite_state(lambda s: s.pop("residual_head.out.bias")),
                         r"tensor 'residual_head.out.bias' \(F32 \[6\]\) is missing"),
    "another dtype": (rewrite_state(lambda s: s.update({"encoder.conv1.bias": s["encoder.conv1.bias"].double()})),
                      r"tensor 'encoder.conv1.bias' is F64 \[256\] in the weights, F32 \[256\] in the network"),
    "a header claiming 10 GiB": (header_claiming_10_gib, "weights are not valid safetensors"),
    "a file over the limit": (over_the_size_limit, "bytes, over the 1073741824-byte limit for weights"),
}


@pytest.mark.parametrize("damage, match", HOSTILE_WEIGHTS.values(), ids=HOSTILE_WEIGHTS.keys())
def test_weights_that_are_not_the_networks_tensors_are_refused(tmp_path, damage, match):
    """Finding 6: the safetensors tensors (names, shapes, dtypes) are compared with the network the config
    describes, and the weights' size is bounded, before the network is built."""
    checkpoint = shipped_copy(tmp_path / "model")
    damage(checkpoint / MODEL_WEIGHTS)
    refused_flat(lambda: load_checkpoint_model(checkpoint, fsnet_factory), match)


BAD_CROPS = {
    "text": ({"min_points": "32"}, "metadata.crop.min_points: expected int, got str '32'"),
    "a float count": ({"min_points": 32.5}, "metadata.crop.min_points: expected int, got float"),
    "negative": ({"radius_scale": -1.0}, "radius_scale must be > 0"),
    "out of range": ({"centre_fraction": 2}, r"centre_fraction must be in \(0, 1\]"),
    "not a number": ({"radius_scale": math.nan}, "metadata.crop: CropConfig.radius_scale must be finite"),
    "unknown field": ({"colour": 3}, r"metadata.crop: unknown field\(s\) \['colour'\]"),
    "a list": ([1, 2], "metadata.crop: expected a JSON object, got list"),
}


@pytest.mark.parametrize("crop, match", BAD_CROPS.values(), ids=BAD_CROPS.keys())
def test_a_bad_crop_in_model_json_is_refused_at_load(tmp_path, crop, match):
    """Finding 6: metadata.crop is typed into a CropConfig at load; a bad one refuses the model."""
    checkpoint = shipped_copy(tmp_path / "model")
    edit_json(checkpoint, lambda d: d["metadata"].update(crop=crop))
    refused_flat(lambda: load_checkpoint_model(checkpoint, fsnet_factory), match)


def test_a_bad_crop_in_the_runs_train_state_is_refused_at_load(tmp_path):
    """Finding 6: the run's train_state.json config.sample.crop (used when model.json records none) is
    checked the same way."""
    checkpoint = shipped_copy(tmp_path / "run" / "checkpoints" / "step-000001")
    edit_json(checkpoint, lambda d: d["metadata"].pop("crop"))
    (checkpoint / TRAIN_STATE).write_text(json.dumps({"config": {"sample": {"crop": {"radius_scale": "wide"}}}}))
    refused_flat(lambda: load_checkpoint_model(checkpoint, fsnet_factory),
                 "train_state.json: config.sample.crop.radius_scale: expected float, got str")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hostile-models")
    settings = infer_settings(tmp)
    shipped_copy(settings.models_dir)
    with running_server(settings, fsnet_factory) as running:
        yield running


def next_load(server, edit: Callable[[dict[str, Any]], object]):
    """Edit the served model.json and wait for the load attempt that follows; returns its LoadEvent."""
    registry = server.service.registry
    before = registry.last_event
    edit_json(server.service.settings.models_dir, edit)
    wait_for(lambda: registry.last_event is not before, what="the load of the edited model.json")
    return registry.last_event


def estimate(server) -> dict[str, Any]:
    with server.client() as client:
        r = client.post("/estimate", json=request_dict(2))
    assert r.status_code == 200, r.text
    assert all(o["error"] is None for o in r.json()["objects"]), r.json()
    return r.json()


@pytest.mark.parametrize("crop, match", [BAD_CROPS["text"], BAD_CROPS["negative"]], ids=["text", "negative"])
def test_a_served_model_whose_model_json_gets_a_bad_crop_keeps_serving(server, crop, match):
    """Finding 6: a bad crop used to go live (warm-up never crops) and turn every /estimate into a 500;
    now the edited model is refused at load and the model already served keeps answering."""
    serving = server.service.registry.current
    event = next_load(server, lambda d: d["metadata"].update(crop=crop))
    assert not event.ok and re.search(match, event.error), event.error
    assert server.service.registry.current is serving
    assert estimate(server)["model_version"] == serving.info.version


def test_an_edit_of_model_json_alone_is_served(server):
    """Finding 8: an edit of model.json alone (same weights) is loaded: the served crop changes."""
    registry = server.service.registry
    before = registry.current
    crop = {"n_points": 512, "min_points": 40, "radius_scale": 1.25, "centre_fraction": 0.5}
    event = next_load(server, lambda d: d["metadata"].update(crop=crop))
    assert event.ok, event.error
    served = registry.current
    assert served is not before and served.info.crop == CropConfig(**crop)
    assert (served.info.sha256, served.info.version) == (before.info.sha256, before.info.version)
    assert served.info.config_sha256 != before.info.config_sha256
    estimate(server)
