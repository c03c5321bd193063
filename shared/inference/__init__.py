"""The inference pipeline: decoding, the model seam, micro-batching, hot reload, zenoh streams.

The service in services/infer/ only wires these to HTTP routes and a zenoh session.
"""

from shared.inference.batcher import BatchOutput, MicroBatcher
from shared.inference.checkpoints import (
    ModelLoadError,
    default_checkpoint,
    load_checkpoint_model,
    resolve_checkpoint,
)
from shared.inference.errors import (
    PROBLEM_JSON,
    BadInput,
    DeadlineExceeded,
    InferenceError,
    InferenceFailed,
    InvalidInput,
    NotReady,
    Overloaded,
    PayloadTooLarge,
    Problem,
    Unauthorized,
    UnsupportedMediaType,
)
from shared.inference.estimator import CropFn, Estimator
from shared.inference.inputs import (
    DecodedFrame,
    decode_frame_objects,
    decode_multipart,
    decode_request,
    parse_estimate_meta,
    parse_estimate_request,
)
from shared.inference.metrics import InferenceMetrics
from shared.inference.model import (
    ModelFactory,
    ModelIdentity,
    ModelInfo,
    PoseModel,
    Prediction,
    TorchPoseModel,
    fsnet_factory,
)
from shared.inference.publish import PosePublisher
from shared.inference.queryable import EstimateQueryable
from shared.inference.registry import LoadEvent, ModelRegistry
from shared.inference.reload import AnnouncementReloader, CheckpointWatcher, fetch_announced_model
from shared.inference.stream import FrameStream
from shared.inference.watch import PoseTable

__all__ = [
    "PROBLEM_JSON", "AnnouncementReloader", "BadInput", "BatchOutput", "CheckpointWatcher", "CropFn",
    "DeadlineExceeded", "DecodedFrame", "EstimateQueryable", "Estimator", "FrameStream",
    "InferenceError", "InferenceFailed", "InferenceMetrics", "InvalidInput", "LoadEvent", "MicroBatcher",
    "ModelFactory", "ModelIdentity", "ModelInfo", "ModelLoadError", "ModelRegistry", "NotReady", "Overloaded",
    "PayloadTooLarge", "PoseModel", "PosePublisher", "PoseTable", "Prediction", "Problem", "TorchPoseModel",
    "Unauthorized", "UnsupportedMediaType", "decode_frame_objects", "decode_multipart", "decode_request",
    "default_checkpoint", "fetch_announced_model", "fsnet_factory", "load_checkpoint_model", "parse_estimate_meta",
    "parse_estimate_request", "resolve_checkpoint",
]
