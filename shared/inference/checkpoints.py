"""Finding and loading inference checkpoints (safetensors weights + JSON config; never pickle).

A checkpoint directory holds ``model.safetensors`` and ``model.json`` (the trainer's layout,
shared/train/checkpoint.py; the optimizer and train state next to them are not needed here).
``--checkpoint`` may name such a directory, its ``model.safetensors``, or a run folder
(``runs/<name>``, whose newest checkpoint is used). Without it the service takes the project's
default model (``models/default/``), else the newest checkpoint under ``runs/``, else nothing.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors

from shared.inference.model import ModelFactory, ModelIdentity, PoseModel
from shared.train.checkpoint import CHECKPOINTS_DIR, MODEL_JSON, MODEL_WEIGHTS, TRAIN_STATE, latest_checkpoint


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
    try:
        tensors = load_safetensors(weights)
    except (SafetensorError, ValueError) as e:
        raise ModelLoadError(f"{identity.origin}: weights are not valid safetensors ({e})") from None
    return factory(model_json, tensors, identity)


def parse_model_json(text: bytes | str, origin: str) -> dict[str, Any]:
    try:
        config = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelLoadError(f"{origin}: {MODEL_JSON} is not JSON ({e})") from None
    if not isinstance(config, dict):
        raise ModelLoadError(f"{origin}: {MODEL_JSON} is not a JSON object")
    return config


def recorded_crop(model_json: dict[str, Any], path: Path | None = None) -> dict[str, Any]:
    """The crop parameters the model was trained with: ``model.json`` ``metadata.crop`` (it travels with
    the weights, announcements included), else the run's ``train_state.json`` ``config.sample.crop``
    next to the weights, else {} (the defaults)."""
    crop = model_json.get("metadata", {}).get("crop") if isinstance(model_json.get("metadata"), dict) else None
    if crop is None and path is not None:
        try:
            crop = json.loads((path / TRAIN_STATE).read_bytes())["config"]["sample"]["crop"]
        except (OSError, ValueError, KeyError, TypeError):
            crop = None
    return crop if isinstance(crop, dict) else {}


def load_checkpoint_model(path: Path, factory: ModelFactory) -> PoseModel:
    """Read, hash and build the checkpoint in directory ``path``."""
    if not _is_checkpoint(path):
        raise ModelLoadError(f"{path} is not a checkpoint (needs {MODEL_WEIGHTS} and {MODEL_JSON})")
    weights = (path / MODEL_WEIGHTS).read_bytes()
    model_json = parse_model_json((path / MODEL_JSON).read_bytes(), str(path))
    sha256 = hashlib.sha256(weights).hexdigest()
    identity = ModelIdentity(version=checkpoint_version(path, model_json, sha256), sha256=sha256, origin=str(path),
                             crop=recorded_crop(model_json, path))
    return build_model(weights, model_json, identity, factory)
