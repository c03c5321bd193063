"""Batch :class:`ObjectSample` s into the tensors the model and the augmentation read.

Batch keys (B objects, N points each), all on the CPU; the trainer moves them to its device:

================  ==========  =======  ==========================================================
key               shape       dtype    meaning
================  ==========  =======  ==========================================================
points            (B, N, 3)   float32  camera-frame points, metres, NOT centred
category          (B,)        int64    index into ``fsnet.shared.categories.CATEGORIES``
seg               (B, N)      int64    1 object / 0 background
rotation          (B, 3, 3)   float32  ``R_cam_from_obj``
translation_m     (B, 3)      float32  ``t_cam_from_obj`` (box centre), metres
size_m            (B, 3)      float32  tight box extents, object frame, metres
symmetric         (B,)        bool     rotation defined only up to a turn about Y
instance_id       (B,)        int64    the object's id in its frame's mask
visible_fraction  (B,)        float32  visible pixels / pixels of the object rendered alone
n_valid           (B,)        int64    distinct valid points before sampling
================  ==========  =======  ==========================================================
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from fsnet.shared.data.samples import ObjectSample

BATCH_KEYS = ("points", "category", "seg", "rotation", "translation_m", "size_m", "symmetric",
              "instance_id", "visible_fraction", "n_valid")


def collate(samples: Sequence[ObjectSample], pin_memory: bool = False) -> dict[str, torch.Tensor]:
    """Stack samples into a batch with the keys of :data:`BATCH_KEYS` (see the module table).

    Args:
        samples: one or more samples with the same point count N.
        pin_memory: page-lock the tensors for asynchronous copies to CUDA (ignored without CUDA).
    """
    if not samples:
        raise ValueError("collate needs at least one sample, got none")
    counts = {len(s.points_cam_m) for s in samples}
    if len(counts) != 1:
        raise ValueError(f"samples must all have the same point count, got {sorted(counts)}")
    batch = {
        "points": np.stack([s.points_cam_m for s in samples]).astype(np.float32),
        "category": np.array([s.category_index for s in samples], dtype=np.int64),
        "seg": np.stack([s.seg for s in samples]).astype(np.int64),
        "rotation": np.stack([s.rotation for s in samples]).astype(np.float32),
        "translation_m": np.stack([s.translation_m for s in samples]).astype(np.float32),
        "size_m": np.stack([s.size_m for s in samples]).astype(np.float32),
        "symmetric": np.array([s.symmetric for s in samples], dtype=bool),
        "instance_id": np.array([s.instance_id for s in samples], dtype=np.int64),
        "visible_fraction": np.array([s.visible_fraction for s in samples], dtype=np.float32),
        "n_valid": np.array([s.n_valid for s in samples], dtype=np.int64),
    }
    tensors = {key: torch.from_numpy(value) for key, value in batch.items()}
    if pin_memory and torch.cuda.is_available():
        tensors = {key: value.pin_memory() for key, value in tensors.items()}
    return tensors
