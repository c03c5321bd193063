"""The per-object preprocessing the service uses: the training code's own (shared/data).

Keeping one implementation for training and inference is what keeps their inputs alike; this
module only adapts :func:`fsnet.shared.data.crop_object` to the estimator's :data:`CropFn` signature,
with the crop the model was trained with (``ModelInfo.crop``: typed and checked when the model
was loaded, shared/inference/checkpoints.py, at the model's own point count).
"""

from __future__ import annotations

import numpy as np

from fsnet.shared.data import SkipReason, crop_object
from fsnet.shared.inference.model import ModelInfo


def training_crop(depth_m: np.ndarray, K: np.ndarray, bbox_xyxy: tuple[float, float, float, float],
                  category: str, model: ModelInfo, rng: np.random.Generator) -> np.ndarray | str:
    """A :data:`~fsnet.shared.inference.estimator.CropFn`: the points of one box, or the reason there are none."""
    result = crop_object(depth_m, K, bbox_xyxy, category, model.crop, rng)
    if isinstance(result, SkipReason):
        return result.message
    return result.points_cam_m
