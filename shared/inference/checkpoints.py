"""Finding and loading inference checkpoints (safetensors weights + JSON config; never pickle).

A checkpoint directory holds ``model.safetensors`` and ``model.json`` (the trainer's layout,
shared/train/checkpoint.py; the optimizer and train state next to them are not needed here).
``--checkpoint`` may name such a directory, its ``model.safetensors``, or a run folder
(``runs/<name>``, whose newest checkpoint is used). Without it the service takes the project's
default model (shared/default_model.py), else the newest checkpoint under ``runs/``, else nothing.

A checkpoint is untrusted input (announcements bring one from the network): weights over
``MAX_WEIGHTS_BYTES`` and a ``model.json`` over :data:`MAX_MODEL_JSON_BYTES` are refused unread,
the recorded crop is typed into a :class:`CropConfig` (a bad one refuses the model), and the
factory checks the config against the weights before it builds anything (for FS-Net:
shared/model/checkpoint.py).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors

from fsnet.shared.config import from_dict
from fsnet.shared.data import CropConfig
from fsnet.shared.inference.model import ModelFactory, ModelIdentity, PoseModel
from fsnet.shared.messages.model import MAX_MODEL_JSON_BYTES, MAX_WEIGHTS_BYTES
from fsnet.shared.train.checkpoint import CHECKPOINTS_DIR, MODEL_JSON, MODEL_WEIGHTS, TRAIN_STATE, latest_checkpoint


class ModelLoadError(ValueError):
    """A checkpoint that cannot become a model: missing files, bad bytes, a mismatching config."""


def _is_checkpoint(path: Path) -> bool:
    return (path / MODEL_WEIGHTS).is_file() and (path / MODEL_JSON).is_file()


def newest_in_run(run_dir: Path) -> Path | None:
    """The checkpoint ``LATEST`` points at, else the highest complete ``step-*`` directory (the trainer's rule)."""
    return latest_checkpoint(run_dir)


def resolve_checkpoint(path: Path) -> Path | None:
    """The checkpoint directory meant by ``path`` (directory, weights file or run folder), or None."""
    if path.is_file() and path.name == MODEL_WEIGHTS:
        path = path.parent
    if _is_checkpoint(path):
        return path
    if (path / CHECKPOINTS_DIR).is_dir():
        return newest_in_run(path)
    return None


def default_checkpoint(models_dir: Path, runs_dir: Path) -> Path | None:
    """The shipped default model, else the most recently written checkpoint of any run, else None."""
    if _is_checkpoint(models_dir):
        return models_dir
    candidates = [c for run in sorted(runs_dir.glob("*")) if (c := newest_in_run(run)) is not None]
    return max(candidates, key=lambda c: (c / MODEL_WEIGHTS).stat().st_mtime_ns, default=None)


def checkpoint_signature(path: Path | None) -> tuple[Any, ...] | None:
    """Changes whenever the checkpoint's files do (cheap: stat only, no hashing)."""
    if path is None:
        return None
    try:
        weights, config = (path / MODEL_WEIGHTS).stat(), (path / MODEL_JSON).stat()
    except FileNotFoundError:
        return None
    return str(path), weights.st_mtime_ns, weights.st_size, config.st_mtime_ns, config.st_size


def checkpoint_version(path: Path, model_json: dict[str, Any], sha256: str) -> str:
    """``model_json["version"]`` when the trainer wrote one, else ``<run>-step000500`` for a run's
    checkpoint (the announcement format), else ``<dir>-<sha256[:8]>`` (a rewritten default changes it)."""
    if isinstance(model_json.get("version"), str) and model_json["version"]:
        return model_json["version"]
    if path.parent.name == CHECKPOINTS_DIR and path.name.startswith("step-"):
        return f"{path.parent.parent.name}-{path.name.replace('-', '')}"
    return f"{path.resolve().name}-{sha256[:8]}"


def build_model(weights: bytes, model_json: dict[str, Any], identity: ModelIdentity,
                factory: ModelFactory) -> PoseModel:
    """Build a model from raw safetensors bytes and its config."""
    if len(weights) > MAX_WEIGHTS_BYTES:
        raise ModelLoadError(f"{identity.origin}: {len(weights)} bytes of weights, over the "
                             f"{MAX_WEIGHTS_BYTES}-byte limit")
    try:
        tensors = load_safetensors(weights)
    except (SafetensorError, ValueError) as e:
        raise ModelLoadError(f"{identity.origin}: weights are not valid safetensors ({e})") from None
    try:
        return factory(model_json, tensors, identity)
    except ValueError as e:  # the factory refuses the config or the weights (FS-Net: ModelCheckpointError)
        raise ModelLoadError(str(e)) from e


def parse_model_json(text: bytes | str, origin: str) -> dict[str, Any]:
    if len(text) > MAX_MODEL_JSON_BYTES:
        raise ModelLoadError(f"{origin}: {MODEL_JSON} has {len(text)} bytes, over the {MAX_MODEL_JSON_BYTES}-byte "
                             f"limit")
    try:
        config = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelLoadError(f"{origin}: {MODEL_JSON} is not JSON ({e})") from None
    if not isinstance(config, dict):
        raise ModelLoadError(f"{origin}: {MODEL_JSON} is not a JSON object")
    return config


def recorded_crop(model_json: dict[str, Any], path: Path | None = None) -> CropConfig:
    """The crop the model was trained with: ``model.json`` ``metadata.crop`` (it travels with the weights,
    announcements included), else the run's ``train_state.json`` ``config.sample.crop`` next to the
    weights, else the defaults. Fields it does not record take the defaults.

    Raises:
        ModelLoadError: a recorded crop that is not a valid :class:`CropConfig` (naming the field), or a
            ``metadata`` that is not a JSON object.
    """
    where = MODEL_JSON if path is None else str(path / MODEL_JSON)
    metadata = model_json.get("metadata", {})
    if not isinstance(metadata, dict):
        raise ModelLoadError(f"{where}: metadata must be a JSON object, got {type(metadata).__name__}")
    if metadata.get("crop") is not None:
        return _typed_crop(metadata["crop"], f"{where}: metadata.crop")
    if path is not None:
        try:
            crop = json.loads((path / TRAIN_STATE).read_bytes())["config"]["sample"]["crop"]
        except (OSError, ValueError, KeyError, TypeError):  # no (readable) train state: not needed to serve
            crop = None
        if crop is not None:
            return _typed_crop(crop, f"{path / TRAIN_STATE}: config.sample.crop")
    return CropConfig()


def _typed_crop(crop: Any, source: str) -> CropConfig:
    """A JSON object of :class:`CropConfig` fields as one, each of its JSON type and in its range."""
    try:
        return from_dict(CropConfig, crop, source)
    except ValueError as e:
        raise ModelLoadError(str(e)) from None


def _read_at_most(path: Path, limit: int, what: str) -> bytes:
    """The bytes of ``path``; one over ``limit`` bytes is refused unread (a file that grows while it is
    read is cut at ``limit + 1`` bytes, and refused)."""
    with path.open("rb") as f:
        size = os.fstat(f.fileno()).st_size
        data = f.read(limit + 1) if size <= limit else b""
    if max(size, len(data)) > limit:
        raise ModelLoadError(f"{path}: {max(size, len(data))} bytes, over the {limit}-byte limit for {what}")
    return data


def load_checkpoint_model(path: Path, factory: ModelFactory) -> PoseModel:
    """Read, hash and build the checkpoint in directory ``path``."""
    if not _is_checkpoint(path):
        raise ModelLoadError(f"{path} is not a checkpoint (needs {MODEL_WEIGHTS} and {MODEL_JSON})")
    weights = _read_at_most(path / MODEL_WEIGHTS, MAX_WEIGHTS_BYTES, "weights")
    config = _read_at_most(path / MODEL_JSON, MAX_MODEL_JSON_BYTES, MODEL_JSON)
    model_json = parse_model_json(config, str(path))
    sha256 = hashlib.sha256(weights).hexdigest()
    identity = ModelIdentity(version=checkpoint_version(path, model_json, sha256), sha256=sha256, origin=str(path),
                             crop=recorded_crop(model_json, path), config_sha256=hashlib.sha256(config).hexdigest())
    return build_model(weights, model_json, identity, factory)
