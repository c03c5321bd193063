"""Pose estimation request and result: the body of ``POST /estimate`` and of the zenoh streams.

- :class:`EstimateRequest` is the JSON request body of ``POST /estimate`` and the payload of a
  query on ``fsnet/estimate``; :class:`EstimateMeta` is the same request without its images, the
  ``meta`` part of a multipart ``POST /estimate``.
- :class:`PoseEstimate` is the HTTP 200 response body and, byte for byte, the JSON payload
  published on ``fsnet/poses/<camera_id>`` and the reply to ``fsnet/estimate``.

FastAPI uses these classes as its request and response models, so the HTTP schema and the
zenoh schema are the same objects and cannot drift apart.
"""

from __future__ import annotations

from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import Field, model_validator

from fsnet.shared.categories import Category
from fsnet.shared.geometry.boxes import box_corners_cam
from fsnet.shared.geometry.rotations import matrix_to_quaternion_xyzw
from fsnet.shared.messages.common import (
    MAX_OBJECTS,
    SCHEMA_VERSION,
    BBoxXYXY,
    Intrinsics,
    Matrix3,
    Message,
    Vec3,
    check_object_count,
    decode_json_message,
    encode_json_message,
)
from fsnet.shared.messages.errors import MessageDecodeError

PNG_BASE64_MAX = 64 * 1024 * 1024
NO_DETECTIONS = ("detections is an empty list: give at least one detection, or leave the field out to have the "
                 "server's detector find the objects")
#: What the server's detector returns by default when a request brings no detections (docs/detection.md
#: says how the score was chosen).
DEFAULT_MIN_SCORE = 0.5
#: Metres per unit of a 16-bit depth PNG unless a request says otherwise: millimetres, as depth cameras write.
DEFAULT_DEPTH_SCALE_M = 0.001


class DepthImage(Message):
    png_base64: str = Field(min_length=1, max_length=PNG_BASE64_MAX, description="base64 of a 16-bit PNG")
    scale_m: float = Field(default=DEFAULT_DEPTH_SCALE_M, gt=0, le=1.0,
                           description="metres per depth unit (0.001: millimetres)")


class ColorImage(Message):
    png_base64: str = Field(min_length=1, max_length=PNG_BASE64_MAX, description="base64 of an 8-bit PNG or JPEG")


class MaskRle(Message):
    """COCO's compressed run-length encoding of an (H, W) mask (what pycocotools' ``mask.encode`` writes:
    runs over the pixels in column-major order, alternately outside and inside, as one string)."""

    size: list[int] = Field(min_length=2, max_length=2, description="[height, width] in pixels")
    counts: str = Field(min_length=1, max_length=PNG_BASE64_MAX, description="the compressed RLE string")


class DetectionMask(Message):
    """An instance mask, the pixels that show the object: exactly one of ``rle`` and ``png_base64``."""

    rle: MaskRle | None = None
    png_base64: str | None = Field(default=None, min_length=1, max_length=PNG_BASE64_MAX, description=(
        "base64 of a single-channel 1- or 8-bit PNG of the image size; nonzero pixels show the object"))

    @model_validator(mode="after")
    def _one_encoding(self) -> DetectionMask:
        if (self.rle is None) == (self.png_base64 is None):
            raise ValueError("a mask gives exactly one of rle and png_base64")
        return self


class Detection(Message):
    """A 2D detection: which category is where in the image, and optionally which of its pixels."""

    category: Category
    bbox_xyxy: BBoxXYXY
    score: float = Field(default=1.0, ge=0, le=1)
    mask: DetectionMask | None = Field(default=None, description=(
        "the object's instance mask: its points are taken only from the masked pixels inside the box (the crop "
        "of mask-based pipelines such as GPV-Pose and HS-Pose); without it, from every pixel of the box"))


class EstimateRequest(Message):
    """Request direction: an RGB-D frame and the 2D detections to estimate poses for."""

    schema_version: Literal[1] = SCHEMA_VERSION
    camera_id: str = Field(default="cam0", min_length=1, max_length=128)
    frame_id: str = Field(default="camera_color_optical_frame", max_length=256)
    stamp_ns: int = Field(default=0, ge=0, description="capture time of the frame, ns since the Unix epoch")
    intrinsics: Intrinsics
    depth: DepthImage
    rgb: ColorImage | None = None
    detections: list[Detection] | None = Field(default=None, min_length=1, max_length=MAX_OBJECTS, description=(
        "objects to estimate, in the order of the answer; left out (or null), the server's 2D detector finds "
        "them, highest score first"))
    min_score: float = Field(default=DEFAULT_MIN_SCORE, ge=0, le=1, description=(
        "without detections: the lowest detector score returned"))
    max_objects: int = Field(default=MAX_OBJECTS, ge=1, le=MAX_OBJECTS, description=(
        "without detections: the most objects returned, highest scores first"))


_REQUEST_FIELDS = EstimateRequest.model_fields


class EstimateMeta(Message):
    """The ``meta`` part of a multipart ``POST /estimate``: the JSON request without its images,
    with the depth scale as a top-level field (the images are the ``depth`` and ``rgb`` files)."""

    schema_version: Literal[1] = SCHEMA_VERSION
    camera_id: str = _REQUEST_FIELDS["camera_id"]
    frame_id: str = _REQUEST_FIELDS["frame_id"]
    stamp_ns: int = _REQUEST_FIELDS["stamp_ns"]
    intrinsics: Intrinsics
    depth_scale_m: float = Field(default=DEFAULT_DEPTH_SCALE_M, gt=0, le=1.0,
                                 description="metres per unit of the depth PNG")
    detections: list[Detection] | None = _REQUEST_FIELDS["detections"]
    min_score: float = _REQUEST_FIELDS["min_score"]
    max_objects: int = _REQUEST_FIELDS["max_objects"]


class ObjectPose(Message):
    """Result for one detection, in the order of the request's detections.

    Pose fields are None exactly when ``error`` says why this detection could not be estimated.
    """

    category: Category
    score: float
    bbox_xyxy: BBoxXYXY
    rotation: Matrix3 | None = Field(default=None, description="R_cam_from_obj, row-major")
    quaternion_xyzw: list[float] | None = Field(default=None, min_length=4, max_length=4)
    translation_m: Vec3 | None = Field(default=None, description="t_cam_from_obj, metres")
    size_m: Vec3 | None = Field(default=None, description="box extents (x, y, z) in the object frame, metres")
    corners_m: list[Vec3] | None = Field(default=None, min_length=8, max_length=8,
                                         description="box corners in the camera frame, order of docs/conventions.md")
    error: str | None = Field(default=None, description="why no pose was estimated; None on success")
    instance_id: int | None = Field(default=None, description="ground-truth instance id, for synthetic frames")


class TimingMs(Message):
    decode: float = Field(ge=0, description="image decoding and the crop of every object")
    detect: float = Field(default=0.0, ge=0, description="the 2D detector (0 when the request brought detections)")
    model: float = Field(ge=0, description="the pose network")
    total: float = Field(ge=0)


class PoseEstimate(Message):
    """Response direction: poses of every requested object in one frame."""

    schema_version: Literal[1] = SCHEMA_VERSION
    model_version: str
    camera_id: str
    frame_id: str
    stamp_ns: int = Field(ge=0, description="capture time of the source frame (not of the inference)")
    source_seq: int | None = Field(default=None, description="sequence number of the source frame, when streamed")
    objects: list[ObjectPose]
    timing_ms: TimingMs


def object_pose(category: str, score: float, bbox_xyxy: list[float], rotation: np.ndarray,
                translation_m: np.ndarray, size_m: np.ndarray, instance_id: int | None = None) -> ObjectPose:
    """A successful :class:`ObjectPose` with the quaternion and corners derived from R, t, size."""
    R = np.asarray(rotation, dtype=np.float64)
    return ObjectPose(category=category, score=score, bbox_xyxy=list(bbox_xyxy), rotation=R.tolist(),
                      quaternion_xyzw=matrix_to_quaternion_xyzw(R).tolist(),
                      translation_m=np.asarray(translation_m, dtype=np.float64).tolist(),
                      size_m=np.asarray(size_m, dtype=np.float64).tolist(),
                      corners_m=box_corners_cam(R, translation_m, size_m).tolist(), instance_id=instance_id)


def failed_object_pose(category: str, score: float, bbox_xyxy: list[float], error: str,
                       instance_id: int | None = None) -> ObjectPose:
    """An :class:`ObjectPose` without a pose, carrying the reason."""
    return ObjectPose(category=category, score=score, bbox_xyxy=list(bbox_xyxy), error=error,
                      instance_id=instance_id)


def encode_pose_estimate(estimate: PoseEstimate) -> bytes:
    return encode_json_message(estimate)


def decode_pose_estimate(payload: bytes | bytearray | memoryview | str) -> PoseEstimate:
    return decode_json_message(payload, PoseEstimate, "pose estimate")


def encode_estimate_request(request: EstimateRequest) -> bytes:
    return encode_json_message(request)


WithDetections = TypeVar("WithDetections", EstimateRequest, EstimateMeta)


def decode_estimate_request(payload: bytes | bytearray | memoryview | str,
                            max_objects: int | None = None) -> EstimateRequest:
    """Refused above ``max_objects`` detections (the server's limit), counted before any is validated."""
    return _decode_with_detections(payload, EstimateRequest, "estimate request", max_objects)


def decode_estimate_meta(payload: bytes | bytearray | memoryview | str, max_objects: int | None = None) -> EstimateMeta:
    return _decode_with_detections(payload, EstimateMeta, "multipart meta", max_objects)


def _decode_with_detections(payload: bytes | bytearray | memoryview | str, model: type[WithDetections], kind: str,
                            max_objects: int | None) -> WithDetections:
    def check_detections(raw: dict[str, Any]) -> None:
        # On the raw list: 2000 detections cost nothing to refuse, and "none" gets its own explanation.
        detections = raw.get("detections")
        if detections == []:
            raise MessageDecodeError("fields", NO_DETECTIONS)
        if isinstance(detections, list):
            check_object_count(len(detections), max_objects, kind)

    return decode_json_message(payload, model, kind, check_detections)
