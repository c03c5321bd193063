"""Turning requests and frames into one decoded form the estimator works on.

Three ways in, one :class:`DecodedFrame` out:
- an :class:`EstimateRequest` (JSON body of ``POST /estimate``, payload of ``fsnet/estimate``),
- the multipart form of ``POST /estimate``: an :class:`EstimateMeta` JSON part plus image files,
- a streamed :class:`Frame`, whose annotated boxes are its detections, or none (``use_labels=False``).

A frame without detections carries a :class:`DetectorQuery` instead: the estimator runs the
server's 2D detector on it and estimates what that finds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from fsnet.shared.inference.errors import BadInput, InvalidInput
from fsnet.shared.inference.images import (
    b64decode,
    check_pixel_budget,
    decode_color_image,
    decode_depth_png,
    decode_mask,
)
from fsnet.shared.messages import (
    Detection,
    EstimateMeta,
    EstimateRequest,
    Frame,
    Intrinsics,
    MessageDecodeError,
    decode_estimate_meta,
    decode_estimate_request,
)
from fsnet.shared.messages.common import MAX_OBJECTS
from fsnet.shared.messages.keys import check_key_chunk
from fsnet.shared.messages.pose import DEFAULT_MIN_SCORE


@dataclass(frozen=True)
class ObjectQuery:
    """One object to estimate. ``error`` set in advance means it cannot be (e.g. not visible)."""

    category: str
    score: float
    bbox_xyxy: tuple[float, float, float, float]
    instance_id: int | None = None
    error: str | None = None
    mask: np.ndarray | None = None  # (H, W) bool instance mask: the crop takes only its pixels


@dataclass(frozen=True)
class DetectorQuery:
    """Find the objects with the server's detector: those scoring ``min_score`` or more, at most ``max_objects``."""

    min_score: float
    max_objects: int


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
    rgb: np.ndarray | None = None  # (H, W, 3) uint8, when the request or frame has colour
    detect: DetectorQuery | None = None  # set exactly when ``objects`` is to come from the detector


@contextmanager
def _inference_errors() -> Iterator[None]:
    """Decode errors as the inference errors they answer with: 400 for bytes that are not JSON, 422 for
    JSON that is not a valid message."""
    try:
        yield
    except MessageDecodeError as e:
        raise (BadInput if e.reason == "json" else InvalidInput)(e.detail) from None


def parse_estimate_request(body: bytes | str, max_objects: int | None = None) -> EstimateRequest:
    """An :class:`EstimateRequest` from JSON bytes: 400 if not JSON, 422 if not a valid request or
    more than ``max_objects`` detections."""
    with _inference_errors():
        return decode_estimate_request(body, max_objects)


def parse_estimate_meta(body: bytes | str, max_objects: int | None = None) -> EstimateMeta:
    with _inference_errors():
        return decode_estimate_meta(body, max_objects)


def _objects(detections: list[Detection], width: int, height: int) -> list[ObjectQuery]:
    objects = []
    for i, d in enumerate(detections):
        box = tuple(d.bbox_xyxy)
        error = None if all(math.isfinite(v) for v in box) else "bbox_xyxy has non-finite coordinates"
        mask = decode_mask(d.mask, width, height, f"detections[{i}].mask") if d.mask is not None else None
        objects.append(ObjectQuery(d.category, d.score, box, error=error, mask=mask))
    return objects


def _decode(fields: EstimateRequest | EstimateMeta, depth_png: bytes, scale_m: float, rgb: bytes | None,
            started: float) -> DecodedFrame:
    try:
        check_key_chunk(fields.camera_id, "camera_id")
    except ValueError as e:
        raise InvalidInput(str(e)) from None
    intr = fields.intrinsics
    depth_m = decode_depth_png(depth_png, scale_m, intr.width, intr.height)
    pixels = decode_color_image(rgb, intr.width, intr.height) if rgb is not None else None
    given = fields.detections is not None
    detect = None if given else DetectorQuery(fields.min_score, fields.max_objects)
    return DecodedFrame(fields.camera_id, fields.frame_id, fields.stamp_ns, None, intr, depth_m,
                        _objects(fields.detections, intr.width, intr.height) if given else [],
                        1e3 * (time.perf_counter() - started),
                        rgb=pixels, detect=detect)


def decode_request(request: EstimateRequest, max_pixels: int | None = None) -> DecodedFrame:
    """Decode the images of a JSON request; 413 for images over ``max_pixels``, before any byte is decoded."""
    started = time.perf_counter()
    _check_budget(request.intrinsics, max_pixels)
    depth = b64decode(request.depth.png_base64, "depth.png_base64")
    rgb = b64decode(request.rgb.png_base64, "rgb.png_base64") if request.rgb is not None else None
    return _decode(request, depth, request.depth.scale_m, rgb, started)


def decode_multipart(meta: EstimateMeta, depth_png: bytes, rgb: bytes | None,
                     max_pixels: int | None = None) -> DecodedFrame:
    """Decode the parts of a multipart request (the files are raw image bytes, not base64)."""
    _check_budget(meta.intrinsics, max_pixels)
    return _decode(meta, depth_png, meta.depth_scale_m, rgb, time.perf_counter())


def _check_budget(intrinsics: Intrinsics, max_pixels: int | None) -> None:
    # The images must then match the intrinsics (checked from their headers): this bounds the images too.
    if max_pixels is not None:
        check_pixel_budget(intrinsics.width, intrinsics.height, max_pixels)


def decode_frame_objects(frame: Frame, detect: DetectorQuery | None = None) -> DecodedFrame:
    """A streamed frame with its annotated 2D boxes as the detections (the stream refuses, and counts,
    frames over the server's object limit before they get here: shared/inference/stream.py); with
    ``detect``, or when the frame has no annotations (a camera), the detector finds them instead."""
    started = time.perf_counter()
    meta = frame.meta
    if detect is not None or not meta.objects:
        return DecodedFrame(meta.source_id, meta.frame_id, meta.stamp_ns, meta.seq, meta.intrinsics, frame.depth_m,
                            [], 1e3 * (time.perf_counter() - started), rgb=frame.rgb,
                            detect=detect or DetectorQuery(DEFAULT_MIN_SCORE, MAX_OBJECTS))
    objects = [ObjectQuery(o.category, 1.0, tuple(o.bbox_xyxy), o.instance_id) if o.bbox_xyxy is not None
               else ObjectQuery(o.category, 1.0, (0.0, 0.0, 0.0, 0.0), o.instance_id,
                                error="not visible in the frame (no 2D box)")
               for o in meta.objects]
    return DecodedFrame(meta.source_id, meta.frame_id, meta.stamp_ns, meta.seq, meta.intrinsics, frame.depth_m,
                        objects, 1e3 * (time.perf_counter() - started), rgb=frame.rgb)
