"""Detector folders: ``model.safetensors`` + ``model.json``, the same two files as a pose model's.

``model.json`` of a detector::

    {"format": "fsnet-detector", "format_version": 1, "kind": "detector",
     "config": <DetectorConfig>, "categories": [...], "code_version": "...", "metadata": {...},
     "classifier": <CropClassifierConfig>}     (only a two-stage detector's)

The weights are the first stage's FCOS state dict and, with a second stage, the classifier's under the
``crop_classifier.`` prefix (shared/detection/classifier.py).

``kind`` tells a detector folder from a pose model folder (whose ``model.json`` has none and reads as
``"pose"``) wherever one may be handed the other: a server's model directory, an announcement. A
training checkpoint folder (``runs/<name>/checkpoints/step-XXXXXX``) holds the same two files, so
:func:`load_detector` reads it directly, and a run folder (its newest checkpoint). Nothing is unpickled.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as safetensors_load
from safetensors.torch import save
from torchvision.models.detection import FCOS

import fsnet.shared
from fsnet.shared.detection.classifier import attach_classifier
from fsnet.shared.detection.config import CropClassifierConfig, DetectorConfig
from fsnet.shared.detection.model import build_detector
from fsnet.shared.files import write_atomic
from fsnet.shared.messages.model import MAX_MODEL_JSON_BYTES, MAX_WEIGHTS_BYTES
from fsnet.shared.model.checkpoint import MODEL_JSON, MODEL_WEIGHTS
from fsnet.shared.train.checkpoint import CHECKPOINTS_DIR, latest_checkpoint

FORMAT = "fsnet-detector"
FORMAT_VERSION = 1
KIND = "detector"


class DetectorCheckpointError(ValueError):
    """A detector folder that is missing, malformed, or does not fit the network it describes."""


def model_kind(description: dict[str, Any]) -> str:
    """``"detector"`` or ``"pose"``: what a ``model.json`` describes."""
    return str(description.get("kind", "pose"))


def detector_json(config: DetectorConfig, classifier: CropClassifierConfig | None = None, **metadata: Any
                  ) -> dict[str, Any]:
    description = {"format": FORMAT, "format_version": FORMAT_VERSION, "kind": KIND, "config": config.to_dict(),
                   "categories": list(config.categories), "code_version": fsnet.shared.__version__,
                   "metadata": metadata}
    if classifier is not None:
        description["classifier"] = classifier.to_dict()
    return description


def config_from_detector_json(description: Any, source: str) -> DetectorConfig:
    """The network config of a detector ``model.json`` (``DetectorCheckpointError`` naming ``source``)."""
    if not isinstance(description, dict) or model_kind(description) != KIND:
        kind = model_kind(description) if isinstance(description, dict) else type(description).__name__
        raise DetectorCheckpointError(f"{source} is not a detector (its model.json describes a {kind} model)")
    if description.get("format") != FORMAT or description.get("format_version") != FORMAT_VERSION:
        raise DetectorCheckpointError(f"{source}: detector format {description.get('format')!r} version "
                                      f"{description.get('format_version')!r}, this code reads {FORMAT!r} "
                                      f"version {FORMAT_VERSION}")
    try:
        return DetectorConfig.from_dict(description.get("config"))
    except ValueError as e:
        raise DetectorCheckpointError(f"{source}: {e}") from None


def classifier_from_detector_json(description: dict[str, Any], source: str) -> CropClassifierConfig | None:
    """The second stage's config of a detector ``model.json``, None for a single-stage detector."""
    if "classifier" not in description:
        return None
    try:
        classifier = CropClassifierConfig.from_dict(description["classifier"])
    except ValueError as e:
        raise DetectorCheckpointError(f"{source}: {e}") from None
    first = config_from_detector_json(description, source)
    if classifier.categories != first.categories:
        raise DetectorCheckpointError(f"{source}: the classifier's categories {list(classifier.categories)} are not "
                                      f"the first stage's {list(first.categories)}")
    return classifier


def save_detector(directory: str | Path, model: FCOS, config: DetectorConfig,
                  classifier: CropClassifierConfig | None = None, **metadata: Any) -> Path:
    """Write ``model.safetensors`` and ``model.json`` of a detector into ``directory`` (each atomically);
    ``classifier`` describes the second stage ``model`` carries, if it carries one."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    # The JSON is made first: a config that cannot be written fails before any file is.
    text = json.dumps(detector_json(config, classifier, **metadata), indent=2, sort_keys=True) + "\n"
    write_atomic(directory / MODEL_WEIGHTS, save({k: v.contiguous() for k, v in model.state_dict().items()}))
    write_atomic(directory / MODEL_JSON, text)
    return directory


def _folder(path: Path) -> Path:
    if (path / CHECKPOINTS_DIR).is_dir():  # a run folder: its newest complete checkpoint
        return latest_checkpoint(path) or path
    return path


def load_detector(path: str | Path, device: str | torch.device = "cpu") -> tuple[FCOS, dict[str, Any]]:
    """The detector in a folder, in eval mode on ``device``, and its ``model.json``.

    Raises:
        DetectorCheckpointError: the folder lacks a file, its JSON or weights are malformed, it holds a
            pose model, or the weights are not exactly the tensors of the network its config describes.
    """
    folder = _folder(Path(path))
    weights, description_file = folder / MODEL_WEIGHTS, folder / MODEL_JSON
    if not (weights.is_file() and description_file.is_file()):
        raise DetectorCheckpointError(f"{folder} is not a detector folder (needs {MODEL_WEIGHTS} and {MODEL_JSON})")
    for file, limit in ((description_file, MAX_MODEL_JSON_BYTES), (weights, MAX_WEIGHTS_BYTES)):
        if file.stat().st_size > limit:  # refused unread
            raise DetectorCheckpointError(f"{file} is {file.stat().st_size} bytes, over {limit}")
    return detector_from_bytes(weights.read_bytes(), description_file.read_bytes(), str(folder), device)


def detector_from_bytes(weights: bytes, model_json: bytes, source: str, device: str | torch.device = "cpu"
                        ) -> tuple[FCOS, dict[str, Any]]:
    """A detector from its two files' bytes (a folder's, or an announcement's); errors name ``source``."""
    if len(model_json) > MAX_MODEL_JSON_BYTES or len(weights) > MAX_WEIGHTS_BYTES:
        raise DetectorCheckpointError(f"{source}: over the size limits of a model")
    try:
        description = json.loads(model_json)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DetectorCheckpointError(f"{source}: {MODEL_JSON} is not JSON ({e})") from None
    config = config_from_detector_json(description, source)
    classifier = classifier_from_detector_json(description, source)
    try:
        state = safetensors_load(weights)
    except (SafetensorError, OSError, ValueError) as e:
        raise DetectorCheckpointError(f"{source}: unreadable safetensors ({e})") from None
    model = build_detector(config)  # bounded config fields keep this network small, whatever the file says
    if classifier is not None:
        attach_classifier(model, classifier)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise DetectorCheckpointError(f"{source}: the weights do not fit the network of its {MODEL_JSON}: {e}"
                                      ) from None
    return model.to(device).eval(), description
