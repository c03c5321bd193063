"""Turning requests and frames into one decoded form the estimator works on.

Three ways in, one :class:`DecodedFrame` out:
- an :class:`EstimateRequest` (JSON body of ``POST /estimate``, payload of ``fsnet/estimate``),
- the multipart form of ``POST /estimate``: an :class:`EstimateMeta` JSON part plus image files,
- a streamed :class:`Frame`, whose annotated boxes are its detections.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import orjson
from pydantic import Field, ValidationError

from shared.inference.errors import BadInput, InvalidInput
from shared.inference.images import b64decode, check_color_image, decode_depth_png
from shared.messages import SCHEMA_VERSION, Detection, EstimateRequest, Frame, Intrinsics
from shared.messages.common import Message, validation_summary
from shared.messages.keys import check_key_chunk

NO_DETECTIONS = "detections are required: there is no 2D detector yet, so give at least one detection"
_REQUEST_FIELDS = EstimateRequest.model_fields


class EstimateMeta(Message):
    """The ``meta`` part of a multipart ``POST /estimate``: the JSON request without its images,
    with the depth scale as a top-level field (the images are the ``depth`` and ``rgb`` files)."""

    schema_version: Literal[1] = SCHEMA_VERSION
    camera_id: str = _REQUEST_FIELDS["camera_id"]
    frame_id: str = _REQUEST_FIELDS["frame_id"]
    stamp_ns: int = _REQUEST_FIELDS["stamp_ns"]
    intrinsics: Intrinsics
    depth_scale_m: float = Field(default=0.001, gt=0, le=1.0, description="metres per unit of the depth PNG")
    detections: list[Detection] = _REQUEST_FIELDS["detections"]


@dataclass(frozen=True)
class ObjectQuery:
    """One object to estimate. ``error`` set in advance means it cannot be (e.g. not visible)."""

    category: str
    score: float
    bbox_xyxy: tuple[float, float, float, float]
    instance_id: int | None = None
    error: str | None = None


@dataclass(frozen=True)
class DecodedFrame:
    camera_id: str
    frame_id: str
    stamp_ns: int
    source_seq: int | None
    intrinsics: Intrinsics
    depth_m: np.ndarray  # (H, W) float32 z-depth, 0 = no measurement
    objects: list[ObjectQuery]
    decode_ms: float


def parse_json_object(body: bytes | str, what: str) -> dict[str, Any]:
    """Strict JSON that is an object: no NaN, Infinity or numbers beyond a double (they would come back out
    as invalid JSON). orjson, not the standard library: a 326 KB request parses in 1.6 ms instead of 4.8 ms,
    which is most of the cost of refusing an oversized one."""
    try:
        raw = orjson.loads(body)
    except orjson.JSONDecodeError as e:
        raise BadInput(f"{what} is not valid JSON ({e})") from None
    if not isinstance(raw, dict):
        raise InvalidInput(f"{what} must be a JSON object, got a JSON {type(raw).__name__}")
    return raw


def check_object_count(count: int, max_objects: int | None, what: str) -> None:
    """Refuse more objects than the server's limit before any of them costs work."""
    if max_objects is not None and count > max_objects:
        raise InvalidInput(f"{what} has {count} objects; this server takes at most {max_objects} "
                           "(FSNET_MAX_OBJECTS)")


def _validate(model: type[Message], raw: dict[str, Any], what: str, max_objects: int | None) -> Any:
    if raw.get("schema_version", SCHEMA_VERSION) != SCHEMA_VERSION:
        raise InvalidInput(f"{what} has schema_version {raw['schema_version']!r}; this service reads "
                           f"version {SCHEMA_VERSION}")
    detections = raw.get("detections")
    if not detections:
        raise InvalidInput(NO_DETECTIONS)
    if isinstance(detections, list):  # counted before validation: 2000 detections cost nothing to refuse
        check_object_count(len(detections), max_objects, what)
    try:
        return model.model_validate(raw)
    except ValidationError as e:
        raise InvalidInput(f"{what}: {validation_summary(e)}") from None


def parse_estimate_request(body: bytes | str, max_objects: int | None = None) -> EstimateRequest:
    """An :class:`EstimateRequest` from JSON bytes: 400 if not JSON, 422 if not a valid request or
    more than ``max_objects`` detections."""
    return _validate(EstimateRequest, parse_json_object(body, "request body"), "request", max_objects)


def parse_estimate_meta(body: bytes | str, max_objects: int | None = None) -> EstimateMeta:
    return _validate(EstimateMeta, parse_json_object(body, "meta part"), "meta", max_objects)


def _objects(detections: list[Detection]) -> list[ObjectQuery]:
    objects = []
    for d in detections:
        box = tuple(d.bbox_xyxy)
        error = None if all(math.isfinite(v) for v in box) else "bbox_xyxy has non-finite coordinates"
        objects.append(ObjectQuery(d.category, d.score, box, error=error))
    return objects


def _decode(fields: EstimateRequest | EstimateMeta, depth_png: bytes, scale_m: float, rgb: bytes | None,
            started: float) -> DecodedFrame:
    try:
        check_key_chunk(fields.camera_id, "camera_id")
    except ValueError as e:
        raise InvalidInput(str(e)) from None
    intr = fields.intrinsics
    depth_m = decode_depth_png(depth_png, scale_m, intr.width, intr.height)
    if rgb is not None:
        check_color_image(rgb, intr.width, intr.height)
    return DecodedFrame(fields.camera_id, fields.frame_id, fields.stamp_ns, None, intr, depth_m,
                        _objects(fields.detections), 1e3 * (time.perf_counter() - started))


def decode_request(request: EstimateRequest) -> DecodedFrame:
    """Decode the images of a JSON request."""
    started = time.perf_counter()
    depth = b64decode(request.depth.png_base64, "depth.png_base64")
    rgb = b64decode(request.rgb.png_base64, "rgb.png_base64") if request.rgb is not None else None
    return _decode(request, depth, request.depth.scale_m, rgb, started)


def decode_multipart(meta: EstimateMeta, depth_png: bytes, rgb: bytes | None) -> DecodedFrame:
    """Decode the parts of a multipart request (the files are raw image bytes, not base64)."""
    return _decode(meta, depth_png, meta.depth_scale_m, rgb, time.perf_counter())


def decode_frame_objects(frame: Frame, max_objects: int | None = None) -> DecodedFrame:
    """A streamed frame with its annotated 2D boxes as the detections (422 above ``max_objects``)."""
    started = time.perf_counter()
    check_object_count(len(frame.meta.objects), max_objects, f"frame {frame.meta.source_id}/{frame.meta.seq}")
    objects = [ObjectQuery(o.category, 1.0, tuple(o.bbox_xyxy), o.instance_id) if o.bbox_xyxy is not None
               else ObjectQuery(o.category, 1.0, (0.0, 0.0, 0.0, 0.0), o.instance_id,
                                error="not visible in the frame (no 2D box)")
               for o in frame.meta.objects]
    meta = frame.meta
    return DecodedFrame(meta.source_id, meta.frame_id, meta.stamp_ns, meta.seq, meta.intrinsics, frame.depth_m,
                        objects, 1e3 * (time.perf_counter() - started))
