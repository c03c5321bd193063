"""Model announcement: train -> infer, published on ``fsnet/models/<name>`` after each checkpoint.

The weights themselves are not in the announcement: an inference service that wants them
queries ``fsnet/models/<name>/weights`` (answered by the trainer) and checks ``sha256``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from shared.messages.common import SCHEMA_VERSION, Message, decode_json_message, encode_json_message


class ModelAnnouncement(Message):
    schema_version: Literal[1] = SCHEMA_VERSION
    name: str = Field(min_length=1, description="model name, the last chunk of the key expression")
    version: str = Field(min_length=1, description="unique version string, e.g. '<run>-step000500'")
    step: int = Field(ge=0, description="training step of the checkpoint")
    preset: str = Field(description="network preset, e.g. 'cpu' or 'paper'")
    representation: str = Field(description="rotation representation, e.g. 'fvr'")
    categories: list[str]
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$", description="SHA-256 of the safetensors weights")
    nbytes: int = Field(ge=0, description="size of the safetensors weights in bytes")
    weights_key: str = Field(description="zenoh key to query for the weights bytes")
    created_ns: int = Field(ge=0, description="wall-clock time the checkpoint was written, ns since the epoch")


def encode_model_announcement(message: ModelAnnouncement) -> bytes:
    return encode_json_message(message)


def decode_model_announcement(payload: bytes | bytearray | memoryview | str) -> ModelAnnouncement:
    return decode_json_message(payload, ModelAnnouncement, "model announcement")
