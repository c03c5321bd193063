"""Model announcement: train -> infer, published on ``fsnet/models/<name>`` after each checkpoint.

The weights themselves are not in the announcement: an inference service that wants them
queries ``weights_key`` (always ``fsnet/models/<name>/weights``, answered by the trainer) and checks
the reply against ``nbytes``, ``sha256`` and ``config_sha256``. ``signature`` (Ed25519 over
:func:`signed_bytes`, shared/security/signing.py) authenticates the announcement, and through the two
digests the weights and config it names; a server refuses an unsigned or wrongly signed one.
Every field is bounded, so an announcement costs a receiver at most a few kilobytes to hold.
"""

from __future__ import annotations

import json
from typing import Annotated, Literal

from pydantic import Field, model_validator

from fsnet.shared.messages.common import SCHEMA_VERSION, Message, decode_json_message, encode_json_message
from fsnet.shared.messages.keys import KEY_CHUNK_PATTERN, model_weights_key

#: The largest weights an announcement may name: far above the paper preset (tens of MB).
MAX_WEIGHTS_BYTES = 1 << 30
#: The largest ``model.json`` a model may have: one is about 3 KB, this leaves 300x that for metadata.
MAX_MODEL_JSON_BYTES = 1 << 20
_SHA256 = r"^[0-9a-f]{64}$"
_Label = Annotated[str, Field(min_length=1, max_length=64, pattern=KEY_CHUNK_PATTERN)]


class ModelAnnouncement(Message):
    schema_version: Literal[1] = SCHEMA_VERSION
    name: _Label = Field(description="model name, the last chunk of the key expression")
    kind: Literal["pose", "detector"] = Field(default="pose", description=(
        "what the weights are: the FS-Net pose network, or the 2D detector (docs/detection.md)"))
    version: str = Field(min_length=1, max_length=128, pattern=r"^[^\x00-\x1f\x7f]+$",
                         description="unique version string, e.g. '<run>-step000500'; no control characters")
    step: int = Field(ge=0, description="training step of the checkpoint")
    preset: _Label = Field(description="network preset, e.g. 'cpu' or 'paper'")
    representation: _Label = Field(description="rotation representation, e.g. 'fvr'")
    categories: list[_Label] = Field(max_length=64)
    sha256: str = Field(pattern=_SHA256, description="SHA-256 of the safetensors weights")
    nbytes: int = Field(ge=0, le=MAX_WEIGHTS_BYTES, description="size of the safetensors weights in bytes")
    config_sha256: str = Field(pattern=_SHA256, description="SHA-256 of the model.json bytes")
    weights_key: str = Field(max_length=256, description="zenoh key to query for the weights: "
                             "fsnet/models/<name>/weights, nothing else")
    created_ns: int = Field(ge=0, description="wall-clock time the checkpoint was written, ns since the epoch")
    signature: str | None = Field(default=None, max_length=128, description=(
        "base64 Ed25519 signature of every other field (signed_bytes); None: unsigned"))

    @model_validator(mode="after")
    def _weights_under_own_key(self) -> ModelAnnouncement:
        # A free weights key would let an announcement make every server query anything ('**').
        if self.weights_key != model_weights_key(self.name):
            raise ValueError(f"weights_key {self.weights_key!r} is not {model_weights_key(self.name)!r}")
        return self


def signed_bytes(message: ModelAnnouncement) -> bytes:
    """The canonical bytes a signature covers: every field but ``signature``, as sorted compact JSON."""
    fields = message.model_dump(mode="json", exclude={"signature"})
    return json.dumps(fields, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()


def encode_model_announcement(message: ModelAnnouncement) -> bytes:
    return encode_json_message(message)


def decode_model_announcement(payload: bytes | bytearray | memoryview | str) -> ModelAnnouncement:
    return decode_json_message(payload, ModelAnnouncement, "model announcement")
