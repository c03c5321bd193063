"""Every message that crosses a service boundary, with its one encode/decode pair.

See docs/messages.md for keys, fields, units and QoS.
"""

from fsnet.shared.messages.common import REAL275_INTRINSICS, SCHEMA_VERSION, Intrinsics
from fsnet.shared.messages.errors import MessageDecodeError
from fsnet.shared.messages.frame import Frame, FrameMeta, ObjectAnnotation, decode_frame, encode_frame, make_frame
from fsnet.shared.messages.model import ModelAnnouncement, decode_model_announcement, encode_model_announcement
from fsnet.shared.messages.pose import (
    ColorImage,
    DepthImage,
    Detection,
    DetectionMask,
    EstimateMeta,
    EstimateRequest,
    MaskRle,
    ObjectPose,
    PoseEstimate,
    TimingMs,
    decode_estimate_meta,
    decode_estimate_request,
    decode_pose_estimate,
    encode_estimate_request,
    encode_pose_estimate,
    failed_object_pose,
    object_pose,
)

__all__ = [
    "REAL275_INTRINSICS", "SCHEMA_VERSION", "ColorImage", "DepthImage", "Detection", "DetectionMask",
    "EstimateMeta", "EstimateRequest", "Frame", "FrameMeta", "Intrinsics", "MaskRle", "MessageDecodeError",
    "ModelAnnouncement",
    "ObjectAnnotation", "ObjectPose", "PoseEstimate", "TimingMs", "decode_estimate_meta", "decode_estimate_request",
    "decode_frame", "decode_model_announcement", "decode_pose_estimate", "encode_estimate_request", "encode_frame",
    "encode_model_announcement", "encode_pose_estimate", "failed_object_pose", "make_frame", "object_pose",
]
