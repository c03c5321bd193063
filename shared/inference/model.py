"""The model-facing seam of the inference service: a small protocol and its torch adapter.

Everything else in the service (batching, reload, HTTP, zenoh) talks to a :class:`PoseModel`
and never to torch or to the network code directly. A :data:`ModelFactory` turns a checkpoint's
JSON config and safetensors weights into a :class:`PoseModel`; :func:`fsnet_factory` is the
one for the project's FS-Net.

CONVENTIONS
- ``points_cam_m``: (B, N, 3) float32, metres, camera frame (the object crop, not centred).
- ``category``: (B,) int64 index into ``info.categories``, the model's one-hot order (for every
  preset the project trains, :data:`fsnet.shared.categories.CATEGORIES`).
- Outputs are camera-from-object: ``rotation`` (B, 3, 3) ``R_cam_from_obj``, ``translation_m``
  (B, 3) the box centre in the camera frame, ``size_m`` (B, 3) box extents, all float64.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from fsnet.shared.data import CropConfig


@dataclass(frozen=True)
class ModelInfo:
    """What the service reports about a loaded model (``/v2/models/fsnet``, responses, metrics)."""

    version: str
    sha256: str
    origin: str  # checkpoint path or zenoh key it came from
    n_points: int
    preset: str
    representation: str
    categories: tuple[str, ...]
    # The crop the service makes the model's input with: the one it was trained with (its recorded
    # parameters, defaults for the rest), at the network's own point count.
    crop: CropConfig = field(default_factory=CropConfig)
    config_sha256: str = ""  # ModelIdentity.config_sha256

    def __post_init__(self) -> None:
        object.__setattr__(self, "crop", dataclasses.replace(self.crop, n_points=self.n_points))


@dataclass(frozen=True)
class Prediction:
    rotation: np.ndarray  # (B, 3, 3)
    translation_m: np.ndarray  # (B, 3)
    size_m: np.ndarray  # (B, 3)

    def __len__(self) -> int:
        return len(self.rotation)

    def rows(self, start: int, stop: int) -> Prediction:
        return Prediction(self.rotation[start:stop], self.translation_m[start:stop], self.size_m[start:stop])


class PoseModel(Protocol):
    info: ModelInfo

    def predict(self, points_cam_m: np.ndarray, category: np.ndarray) -> Prediction:
        """Poses and sizes of B objects; see the module CONVENTIONS for shapes."""
        ...


@dataclass(frozen=True)
class ModelIdentity:
    """Where a model came from, known before it is built."""

    version: str
    sha256: str  # of the weights
    origin: str
    crop: CropConfig = field(default_factory=CropConfig)  # from the training run, when the checkpoint has it
    # SHA-256 of the model.json bytes (what ModelAnnouncement.config_sha256 announces): with ``sha256`` and
    # ``version`` it tells whether a candidate is the model already served; "" where the loader had none.
    config_sha256: str = ""


#: Builds a model from its checkpoint: (model JSON config, safetensors weights, identity) -> model.
ModelFactory = Callable[[dict[str, Any], dict[str, torch.Tensor], ModelIdentity], PoseModel]


class TorchPoseModel:
    """A :class:`PoseModel` around a torch module in eval mode. ``estimate(points, category)`` (default: the
    module itself) returns anything with ``rotation``, ``translation_m`` and ``size_m`` tensors (the FS-Net
    interface)."""

    def __init__(self, module: torch.nn.Module, info: ModelInfo, estimate: Callable[..., Any] | None = None):
        self.module = module.eval()
        self.info = info
        self._estimate = estimate or self.module

    def predict(self, points_cam_m: np.ndarray, category: np.ndarray) -> Prediction:
        with torch.inference_mode():
            out = self._estimate(torch.from_numpy(np.ascontiguousarray(points_cam_m, dtype=np.float32)),
                                 torch.from_numpy(np.ascontiguousarray(category, dtype=np.int64)))
        return Prediction(rotation=out.rotation.double().numpy(), translation_m=out.translation_m.double().numpy(),
                          size_m=out.size_m.double().numpy())


def check_prediction(prediction: Prediction, batch: int) -> None:
    """Raise ValueError unless the prediction has the documented shapes for ``batch`` objects."""
    shapes = {"rotation": (batch, 3, 3), "translation_m": (batch, 3), "size_m": (batch, 3)}
    for name, shape in shapes.items():
        got = np.shape(getattr(prediction, name))
        if got != shape:
            raise ValueError(f"model returned {name} of shape {got}, expected {shape}")


def fsnet_factory(model_json: dict[str, Any], weights: dict[str, torch.Tensor], identity: ModelIdentity,
                  draws_per_object: int = 1) -> PoseModel:
    """The project's FS-Net from its checkpoint JSON and weights (shared/model checks format, preset, shapes),
    each pose averaged over ``draws_per_object`` draws (:meth:`FSNet.estimate`)."""
    from fsnet.shared.model import build_model  # the network code loads with the first model, not with this module

    module = build_model(model_json, weights, source=identity.origin)
    config = module.config
    info = ModelInfo(identity.version, identity.sha256, identity.origin, config.n_points, config.preset,
                     config.rotation.name, tuple(config.categories), identity.crop, identity.config_sha256)
    return TorchPoseModel(module, info, functools.partial(module.estimate, draws_per_object=draws_per_object))
