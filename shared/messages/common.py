"""Building blocks shared by several messages: schema version, intrinsics, JSON codec."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import numpy as np
import orjson
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from fsnet.shared.geometry.camera import intrinsics_matrix
from fsnet.shared.messages.errors import MessageDecodeError

#: Version of every message schema in this build. A receiver refuses other versions.
SCHEMA_VERSION = 1

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Matrix3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]
BBoxXYXY = Annotated[list[float], Field(min_length=4, max_length=4,
                                        description="(x1, y1, x2, y2) in pixels; see docs/conventions.md")]
MAX_IMAGE_SIDE = 8192
#: The most objects one message may carry (a request's detections, a frame's annotations); a server's
#: own limit (``FSNET_MAX_OBJECTS``) may be lower.
MAX_OBJECTS = 256


class Message(BaseModel):
    """Base of every message: strict about unknown fields so typos fail loudly."""

    model_config = ConfigDict(extra="forbid", frozen=True)


MIN_FOCAL_PX, MAX_FOCAL_PX = 1.0, 1e5


class Intrinsics(Message):
    """Pinhole intrinsics of an undistorted image, pixels; OpenCV pixel-centre convention.

    The bounds are physical: a focal length of 1 pixel is a field of view near 180 degrees on a
    2-pixel image and 100 000 pixels a telescope, so anything outside is a unit mistake or an attack
    (a focal length of 1e-40 made every back-projected point infinite). The principal point lies
    within one image size of the image.
    """

    fx: float = Field(ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, description="focal length along x, pixels")
    fy: float = Field(ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, description="focal length along y, pixels")
    cx: float = Field(description="principal point x (column), pixels, in [-width, 2 width]")
    cy: float = Field(description="principal point y (row), pixels, in [-height, 2 height]")
    width: int = Field(gt=0, le=MAX_IMAGE_SIDE, description="image width, pixels")
    height: int = Field(gt=0, le=MAX_IMAGE_SIDE, description="image height, pixels")

    @model_validator(mode="after")
    def _principal_point_near_image(self) -> Intrinsics:
        # A principal point far outside the image is always a unit or ordering mistake.
        if not (-self.width <= self.cx <= 2 * self.width and -self.height <= self.cy <= 2 * self.height):
            raise ValueError(f"principal point ({self.cx}, {self.cy}) is far outside a "
                             f"{self.width}x{self.height} image")
        return self

    def matrix(self) -> np.ndarray:
        """The 3x3 float64 matrix K (fsnet.shared.geometry.camera.intrinsics_matrix)."""
        return intrinsics_matrix(self.fx, self.fy, self.cx, self.cy)


#: The NOCS REAL275 camera, the default everywhere a camera is needed.
REAL275_INTRINSICS = Intrinsics(fx=591.0125, fy=590.16775, cx=322.525, cy=244.11084, width=640, height=480)

M = TypeVar("M", bound=BaseModel)


def check_schema_version(version: object, kind: str) -> None:
    """Raise :class:`MessageDecodeError` unless ``version`` is this build's schema version."""
    if version != SCHEMA_VERSION:
        raise MessageDecodeError("schema_version", f"{kind} has schema_version {version!r}; "
                                 f"this build reads version {SCHEMA_VERSION}")


def validation_summary(err: ValidationError, limit: int = 3) -> str:
    """A one-line summary of a pydantic error: ``field.path: message; ...``."""
    parts = []
    for e in err.errors()[:limit]:
        loc = ".".join(str(p) for p in e["loc"]) or "(root)"
        parts.append(f"{loc}: {e['msg']}")
    more = len(err.errors()) - limit
    return "; ".join(parts) + (f"; and {more} more" if more > 0 else "")


def _json_object(payload: bytes | bytearray | memoryview | str, kind: str) -> dict[str, Any]:
    """Strict JSON that is an object: no NaN, Infinity or numbers beyond a double (they would come back out
    as invalid JSON). orjson, not the standard library: a 326 KB request parses in 1.6 ms instead of 4.8 ms,
    which is most of the cost of refusing an oversized one."""
    try:
        raw = orjson.loads(payload)
    except orjson.JSONDecodeError as e:
        raise MessageDecodeError("json", f"{kind} is not valid JSON ({e})") from None
    if not isinstance(raw, dict):
        raise MessageDecodeError("fields", f"{kind} must be a JSON object, got a JSON {type(raw).__name__}")
    return raw


def check_object_count(count: int, max_objects: int | None, kind: str) -> None:
    """Refuse more objects than the server's limit before any of them costs work."""
    if max_objects is not None and count > max_objects:
        raise MessageDecodeError("fields", f"{kind} has {count} objects; this server takes at most {max_objects} "
                                 "(FSNET_MAX_OBJECTS)")


def decode_json_message(payload: bytes | bytearray | memoryview | str, model: type[M], kind: str,
                        check_raw: Callable[[dict[str, Any]], None] | None = None) -> M:
    """Decode a JSON message: strict JSON, its schema version, then ``check_raw`` on the raw object (the
    cheap checks that refuse a message before its fields cost any work), then its fields."""
    raw = _json_object(payload, kind)
    # A missing version means "the current one" (HTTP clients omit it); a different one is refused.
    check_schema_version(raw.get("schema_version", SCHEMA_VERSION), kind)
    if check_raw is not None:
        check_raw(raw)
    try:
        return model.model_validate(raw)
    except ValidationError as e:
        raise MessageDecodeError("fields", f"{kind}: {validation_summary(e)}") from None


def encode_json_message(message: BaseModel) -> bytes:
    """UTF-8 JSON of a message."""
    return message.model_dump_json().encode()
