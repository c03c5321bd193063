"""The data path from frames to batches: crop, box jitter, relabelling, samples, collate, replay.

See docs/data-pipeline.md for every step with its parameters and equations.
"""

from fsnet.shared.data.box_jitter import BoxJitterConfig, jitter_bbox
from fsnet.shared.data.collate import BATCH_KEYS, collate
from fsnet.shared.data.crop import (
    CropConfig,
    ObjectPoints,
    WindowedPoints,
    crop_object,
    object_points,
    window_radius_m,
    windowed_points,
)
from fsnet.shared.data.prefetch import BatchPrefetcher
from fsnet.shared.data.relabel import box_labels, mask_labels
from fsnet.shared.data.replay import EmptyReplayBufferError, ReplayBuffer, ReplayStarvedError, ReplayStats
from fsnet.shared.data.samples import (
    ObjectSample,
    SampleConfig,
    eligibility,
    eligible_objects,
    object_sample,
    samples_from_frame,
)
from fsnet.shared.data.skips import SkipReason

__all__ = [
    "BATCH_KEYS", "BatchPrefetcher", "BoxJitterConfig", "CropConfig", "EmptyReplayBufferError",
    "ObjectPoints", "ObjectSample", "ReplayBuffer", "ReplayStarvedError", "ReplayStats", "SampleConfig",
    "SkipReason", "WindowedPoints", "box_labels", "collate", "crop_object", "eligibility", "eligible_objects",
    "jitter_bbox", "mask_labels", "object_points", "object_sample", "samples_from_frame", "window_radius_m",
    "windowed_points",
]
