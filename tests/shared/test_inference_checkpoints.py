"""Finding, naming, loading and watching inference checkpoints."""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import pytest

from fsnet.shared.data import CropConfig
from fsnet.shared.inference import (
    InferenceMetrics,
    ModelLoadError,
    ModelRegistry,
    default_checkpoint,
    fsnet_factory,
    load_checkpoint_model,
    resolve_checkpoint,
)
from fsnet.shared.inference.checkpoints import checkpoint_version
from fsnet.shared.inference.reload import CheckpointWatcher, registry_loader
from fsnet.shared.train.checkpoint import MODEL_JSON, MODEL_WEIGHTS
from tests.shared.test_inference_support import N_POINTS, tiny_factory, tiny_model_json, wait_for, write_checkpoint

SHIPPED = Path(__file__).resolve().parents[2] / "models" / "default"


def test_a_checkpoint_path_may_be_the_directory_its_weights_or_the_run(tmp_path):
    run = tmp_path / "run"
    write_checkpoint(run, 1, seed=0)
    second = write_checkpoint(run, 2, seed=1)
    assert resolve_checkpoint(second) == second
    assert resolve_checkpoint(second / MODEL_WEIGHTS) == second
    assert resolve_checkpoint(run) == second  # LATEST
    (run / "checkpoints" / "LATEST").unlink()
    assert resolve_checkpoint(run) == second  # highest step
    assert resolve_checkpoint(tmp_path) is None


def test_default_is_the_shipped_model_then_the_newest_run_then_nothing(tmp_path):
    models, runs = tmp_path / "models" / "default", tmp_path / "runs"
    assert default_checkpoint(models, runs) is None
    older = write_checkpoint(runs / "b-older", 9, seed=0)
    newer = write_checkpoint(runs / "a-newer", 1, seed=1)
    os.utime(older / MODEL_WEIGHTS, ns=(1, 1))
    assert default_checkpoint(models, runs) == newer  # by write time, not by name or step
    shutil.copytree(older, models)
    assert default_checkpoint(models, runs) == models


def test_versions(tmp_path):
    ckpt = write_checkpoint(tmp_path / "myrun", 500, seed=0)
    assert checkpoint_version(ckpt, {}, "ab" * 32) == "myrun-step000500"
    assert checkpoint_version(ckpt, {"version": "given"}, "ab" * 32) == "given"
    flat = tmp_path / "default"
    shutil.copytree(ckpt, flat)
    assert checkpoint_version(flat, {}, "ab" * 32) == "default-abababab"  # a rewritten default changes it


def test_the_training_run_crop_parameters_travel_with_the_model(tmp_path):
    ckpt = write_checkpoint(tmp_path / "run", 1, seed=0)
    state = json.loads((ckpt / "train_state.json").read_text())
    state["config"] = {"sample": {"crop": {"n_points": 1028, "min_points": 50, "radius_scale": 1.2}}}
    (ckpt / "train_state.json").write_text(json.dumps(state))
    crop = load_checkpoint_model(ckpt, tiny_factory).info.crop
    assert crop == CropConfig(n_points=N_POINTS, min_points=50, radius_scale=1.2)  # the network's point count
    described = json.loads((ckpt / MODEL_JSON).read_text())
    (ckpt / MODEL_JSON).write_text(json.dumps({**described, "metadata": {"crop": {"min_points": 40}}}))
    assert load_checkpoint_model(ckpt, tiny_factory).info.crop == CropConfig(n_points=N_POINTS, min_points=40)


@pytest.mark.parametrize("damage, message", [
    (lambda c: (c / MODEL_WEIGHTS).write_bytes(b"garbage"), "not valid safetensors"),
    (lambda c: (c / MODEL_JSON).write_text("{"), "is not JSON"),
    (lambda c: (c / MODEL_JSON).unlink(), "is not a checkpoint"),
])
def test_broken_checkpoints_say_what_is_wrong(tmp_path, damage, message):
    ckpt = write_checkpoint(tmp_path / "run", 1, seed=0)
    damage(ckpt)
    with pytest.raises(ModelLoadError, match=message):
        load_checkpoint_model(ckpt, tiny_factory)


def test_a_config_that_does_not_fit_the_weights_fails_to_load(tmp_path):
    ckpt = write_checkpoint(tmp_path / "run", 1, seed=0)
    (ckpt / MODEL_JSON).write_text(json.dumps(tiny_model_json(hidden=16)))
    with pytest.raises(RuntimeError, match="size mismatch"):
        load_checkpoint_model(ckpt, tiny_factory)


def test_the_watcher_loads_at_start_and_again_on_every_new_checkpoint(tmp_path):
    run = tmp_path / "run"
    registry = ModelRegistry(InferenceMetrics())
    watcher = CheckpointWatcher(lambda: resolve_checkpoint(run), registry_loader(registry, tiny_factory),
                                interval_s=0.05)

    def serving(version: str) -> bool:
        return registry.current is not None and registry.current.info.version == version

    try:
        assert registry.wait_idle(10) and registry.current is None  # nothing there yet: not ready
        write_checkpoint(run, 1, seed=0)
        wait_for(lambda: serving("run-step000001"), what="the first checkpoint")
        write_checkpoint(run, 2, seed=1)
        wait_for(lambda: serving("run-step000002"), what="the second checkpoint")
        (resolve_checkpoint(run) / MODEL_WEIGHTS).write_bytes(b"broken in place")
        wait_for(lambda: registry.last_event is not None and not registry.last_event.ok, what="the failed load")
        assert serving("run-step000002") and "safetensors" in registry.last_event.error
    finally:
        watcher.close()
        registry.close()


def test_an_edit_of_model_json_alone_is_loaded_and_an_unchanged_one_is_not(tmp_path, caplog):
    """The served model's identity includes its model.json: the watcher loads a config-only edit (here a
    new crop, same weights); the same bytes written again are not loaded again."""
    checkpoint = tmp_path / "default"
    shutil.copytree(SHIPPED, checkpoint)
    registry = ModelRegistry(InferenceMetrics())
    watcher = CheckpointWatcher(lambda: checkpoint, registry_loader(registry, fsnet_factory), watch=False)  # by hand
    try:
        assert registry.wait_idle(60) and registry.current is not None, registry.last_event
        first = registry.current
        assert first.info.crop == CropConfig(n_points=512, min_points=32, radius_scale=1.0, centre_fraction=0.5)
        described = json.loads((checkpoint / MODEL_JSON).read_text())
        described["metadata"]["crop"].update(min_points=40, radius_scale=1.25)
        (checkpoint / MODEL_JSON).write_text(json.dumps(described))
        watcher.poll()
        assert registry.wait_idle(60) and registry.last_event.ok, registry.last_event
        second = registry.current
        assert second is not first and second.info.crop == CropConfig(n_points=512, min_points=40, radius_scale=1.25)
        assert (second.info.sha256, second.info.version) == (first.info.sha256, first.info.version)
        assert second.info.config_sha256 != first.info.config_sha256
        event = registry.last_event
        (checkpoint / MODEL_JSON).write_text(json.dumps(described))  # the same bytes, a new mtime for the watcher
        os.utime(checkpoint / MODEL_JSON, ns=(1, 1))
        with caplog.at_level(logging.DEBUG, logger="fsnet.shared.inference.registry"):
            watcher.poll()
            assert registry.wait_idle(60)
        assert "is the model already served" in caplog.text  # loaded, recognised, not warmed nor swapped
        assert registry.current is second and registry.last_event is event
    finally:
        watcher.close()
        registry.close()
