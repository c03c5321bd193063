"""Reading ``POST /estimate`` bodies: JSON or multipart, into the decoded form of shared/inference."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from fastapi import Request
from pydantic import Field
from starlette.datastructures import UploadFile

from fsnet.services.infer.settings import InferSettings
from fsnet.shared.inference import (
    DecodedFrame,
    InvalidInput,
    UnsupportedMediaType,
    decode_multipart,
    decode_request,
    parse_estimate_meta,
    parse_estimate_request,
)
from fsnet.shared.messages import EstimateMeta, EstimateRequest
from fsnet.shared.messages.common import Message

JSON = "application/json"
MULTIPART = "multipart/form-data"
_META_LIMIT = 1024 * 1024


# The form's model gives the OpenAPI schema and the part names; the form itself is read part by part
# below, its meta part through parse_estimate_meta (the one decoder of EstimateMeta).
class EstimateMultipart(Message):
    """The multipart form of ``POST /estimate``: the request JSON without its images, and the images as files."""

    meta: EstimateMeta
    depth: bytes = Field(description="16-bit PNG")
    rgb: bytes | None = Field(default=None, description="8-bit PNG or JPEG")


#: The body of ``POST /estimate`` by content type: what :func:`read_estimate_input` reads, and its schema.
BODY_MODELS = {JSON: EstimateRequest, MULTIPART: EstimateMultipart}
_PARTS = frozenset(EstimateMultipart.model_fields)


def _settings(request: Request) -> InferSettings:
    return request.app.state.service.settings


async def read_estimate_input(request: Request) -> DecodedFrame:
    """Parse and decode the request body off the event loop; errors are problems (400/413/415/422)."""
    media_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media_type == JSON:
        body = await request.body()
        parsed = await asyncio.to_thread(parse_estimate_request, body, _settings(request).max_objects)
        return await _decode(request, lambda: decode_request(parsed, _settings(request).max_image_pixels))
    if media_type == MULTIPART:
        return await _read_multipart(request)
    raise UnsupportedMediaType(f"content type {media_type or '(none)'!r} is not {JSON!r} or {MULTIPART!r}")


async def _part_bytes(value: UploadFile | str | None) -> bytes | None:
    if value is None:
        return None
    if isinstance(value, UploadFile):
        return await value.read()
    return value.encode()


async def _read_multipart(request: Request) -> DecodedFrame:
    async with request.form(max_files=len(_PARTS), max_fields=len(_PARTS), max_part_size=_META_LIMIT) as form:
        unknown = set(form.keys()) - _PARTS
        if unknown:
            raise InvalidInput(f"unknown multipart parts {sorted(unknown)}; expected meta, depth and optional rgb")
        for name in sorted(_PARTS):
            if (count := len(form.getlist(name))) > 1:
                raise InvalidInput(f"the multipart part {name!r} appears {count} times; send each part once")
        meta = await _part_bytes(form.get("meta"))
        if meta is None:
            raise InvalidInput("the multipart request needs a meta part (the request JSON without images)")
        depth_part, rgb_part = form.get("depth"), form.get("rgb")
        if depth_part is None:
            raise InvalidInput("the multipart request needs a depth file part (a 16-bit PNG)")
        if not isinstance(depth_part, UploadFile) or not isinstance(rgb_part, UploadFile | None):
            raise InvalidInput("depth (and rgb, if given) must be file parts with the raw image bytes")
        depth, rgb = await _part_bytes(depth_part), await _part_bytes(rgb_part)
    parsed = await asyncio.to_thread(parse_estimate_meta, meta, _settings(request).max_objects)
    return await _decode(request, lambda: decode_multipart(parsed, depth, rgb, _settings(request).max_image_pixels))


async def _decode(request: Request, decode: Callable[[], DecodedFrame]) -> DecodedFrame:
    """Decode off the event loop, at most FSNET_MAX_CONCURRENT_DECODES requests at once (the others wait
    their turn); ``decode`` refuses images over the pixel budget before decoding any."""
    async with _decode_slots(request):
        return await asyncio.to_thread(decode)


def _decode_slots(request: Request) -> asyncio.Semaphore:
    """The app's semaphore of FSNET_MAX_CONCURRENT_DECODES, made on first use (in the loop that serves it)."""
    state = request.app.state
    if getattr(state, "decode_slots", None) is None:
        state.decode_slots = asyncio.Semaphore(state.service.settings.max_concurrent_decodes)
    return state.decode_slots
