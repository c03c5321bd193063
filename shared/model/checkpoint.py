"""Model checkpoints: safetensors weights plus a JSON description; nothing is ever unpickled.

A model checkpoint is a directory with ``model.safetensors`` (the state dict) and ``model.json``
(the :class:`FSNetConfig` that rebuilds the network, the preset, the rotation representation's
parameters, the category list and mean sizes, the code version, and free-form metadata such as the
training step). These are the same two files, under the same names, that the trainer's checkpoint
directories hold (shared/train/checkpoint.py), so :func:`load_model` reads those directly.

Loading checks the format, rebuilds the network from the JSON alone, loads the weights strictly
(every tensor present, every shape right) and, when asked for a preset, refuses a checkpoint of
another preset with a message that says which one it is.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

import shared
from shared.model.config import FSNetConfig
from shared.model.fsnet import FSNet
from shared.model.gcn3d import Impl

MODEL_WEIGHTS = "model.safetensors"
MODEL_JSON = "model.json"
FORMAT = "fsnet-model"
FORMAT_VERSION = 1


class ModelCheckpointError(ValueError):
    """A model checkpoint that is missing, malformed, or does not fit the network it describes."""


class PresetMismatchError(ModelCheckpointError):
    """A checkpoint trained with another preset than the one asked for."""


def model_json(model: FSNet, **metadata: Any) -> dict[str, Any]:
    """The JSON description of ``model`` (``metadata``: JSON-able extras, e.g. ``step``)."""
    cfg = model.config
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "preset": cfg.preset,
        "representation": cfg.to_dict()["rotation"],
        "categories": list(cfg.categories),
        "mean_size_m": {c: list(s) for c, s in zip(cfg.categories, cfg.mean_size_m, strict=True)},
        "code_version": shared.__version__,
        "config": cfg.to_dict(),
        "metadata": metadata,
    }


def model_state(model: FSNet) -> dict[str, torch.Tensor]:
    """The state dict as contiguous CPU tensors, ready for safetensors."""
    return {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}


def config_from_json(description: dict[str, Any], expected_preset: str | None = None, source: str = "checkpoint"
                     ) -> FSNetConfig:
    """The config in a model JSON, checked; ``expected_preset`` refuses another preset."""
    if description.get("format") != FORMAT or description.get("format_version") != FORMAT_VERSION:
        raise ModelCheckpointError(f"{source} is not an {FORMAT} v{FORMAT_VERSION} checkpoint "
                                   f"(format={description.get('format')!r}, "
                                   f"version={description.get('format_version')!r})")
    try:
        config = FSNetConfig.from_dict(description["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelCheckpointError(f"{source}: malformed model config: {exc}") from exc
    if description.get("preset") != config.preset:
        raise ModelCheckpointError(f"{source}: preset {description.get('preset')!r} disagrees with its config "
                                   f"({config.preset!r})")
    if expected_preset is not None and config.preset != expected_preset:
        raise PresetMismatchError(f"{source} holds a {config.preset!r} model, not {expected_preset!r}: use "
                                  f"--preset {config.preset}, or a checkpoint trained with --preset {expected_preset}")
    return config


def build_model(description: dict[str, Any], state: dict[str, torch.Tensor], expected_preset: str | None = None,
                device: str | torch.device = "cpu", impl: Impl = "fast", source: str = "checkpoint") -> FSNet:
    """Rebuild the network from its JSON description and load ``state`` strictly (train mode, as built)."""
    config = config_from_json(description, expected_preset, source)
    model = FSNet(config, impl=impl)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise ModelCheckpointError(f"{source}: weights do not fit the {config.preset!r} network: {exc}") from exc
    return model.to(device)


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    write(tmp)
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save_model(directory: str | Path, model: FSNet, **metadata: Any) -> Path:
    """Write ``model.safetensors`` and ``model.json`` into ``directory`` (each file atomically); returns it."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    state = model_state(model)
    text = json.dumps(model_json(model, **metadata), indent=2, sort_keys=True) + "\n"
    _atomic_write(directory / MODEL_WEIGHTS, lambda p: save_file(state, str(p)))
    _atomic_write(directory / MODEL_JSON, lambda p: p.write_text(text))
    return directory


def load_model(path: str | Path, expected_preset: str | None = None, device: str | torch.device = "cpu",
               impl: Impl = "fast") -> FSNet:
    """Load a checkpoint directory (or its ``model.safetensors``); the model comes back in eval mode.

    Raises:
        ModelCheckpointError: missing files, another format, weights that do not fit.
        PresetMismatchError: ``expected_preset`` given and the checkpoint is of another preset.
    """
    path = Path(path)
    directory = path.parent if path.name == MODEL_WEIGHTS else path
    weights, description_path = directory / MODEL_WEIGHTS, directory / MODEL_JSON
    if not weights.is_file() or not description_path.is_file():
        raise ModelCheckpointError(f"{directory} is not a model checkpoint (needs {MODEL_WEIGHTS} and {MODEL_JSON})")
    try:
        description = json.loads(description_path.read_text())
    except json.JSONDecodeError as exc:
        raise ModelCheckpointError(f"{description_path}: not valid JSON: {exc}") from exc
    config_from_json(description, expected_preset, str(directory))  # refuse before reading the weights
    state = load_file(str(weights), device="cpu")
    model = build_model(description, state, expected_preset, device, impl, str(directory))
    return model.eval()
