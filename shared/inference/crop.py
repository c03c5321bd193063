"""The per-object preprocessing the service uses: the training code's own (shared/data).

Keeping one implementation for training and inference is what keeps their inputs alike; this
module only adapts :func:`shared.data.crop_object` to the estimator's :data:`CropFn` signature,
with the crop parameters the model was trained with (its point count, and the rest of the
training run's ``CropConfig`` when the checkpoint records it).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from shared.data import CropConfig, SkipReason, crop_object
from shared.inference.model import ModelInfo

_CROP_FIELDS = frozenset(f.name for f in dataclasses.fields(CropConfig))


def crop_config(model: ModelInfo) -> CropConfig:
    """The training crop of ``model``: its recorded parameters, its point count, defaults for the rest."""
    recorded = {k: v for k, v in model.crop.items() if k in _CROP_FIELDS}
    return CropConfig(**{**recorded, "n_points": model.n_points})


def training_crop(depth_m: np.ndarray, K: np.ndarray, bbox_xyxy: tuple[float, float, float, float],
                  category: str, model: ModelInfo, rng: np.random.Generator) -> np.ndarray | str:
    """A :data:`~shared.inference.estimator.CropFn`: the points of one box, or the reason there are none."""
    result = crop_object(depth_m, K, bbox_xyxy, category, crop_config(model), rng)
    if isinstance(result, SkipReason):
        return result.message
    return result.points_cam_m
