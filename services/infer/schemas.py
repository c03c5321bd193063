"""Response schemas of the operations endpoints (the estimate schemas live in shared/messages)."""

from __future__ import annotations

from pydantic import BaseModel, Field


class LiveResponse(BaseModel):
    live: bool


class ReadyResponse(BaseModel):
    ready: bool
    model_version: str | None = None
    detail: str | None = None


class TensorSpec(BaseModel):
    name: str
    datatype: str
    shape: list[int] = Field(description="-1 for the batch dimension")


class LoadStatus(BaseModel):
    """The latest model load attempt; ``ok`` false means the previous model is still served."""

    origin: str
    ok: bool
    version: str | None
    error: str | None
    at_ns: int


class ModelMetadata(BaseModel):
    """Open Inference Protocol model metadata plus what a person needs to know about the model."""

    name: str = "fsnet"
    platform: str = "pytorch"
    ready: bool
    loading: bool = Field(description="a new model is being loaded and warmed up in the background")
    versions: list[str]
    version: str | None = None
    preset: str | None = None
    representation: str | None = None
    categories: list[str] = Field(default_factory=list)
    n_points: int | None = None
    sha256: str | None = None
    origin: str | None = Field(default=None, description="checkpoint path or zenoh key it was loaded from")
    last_load: LoadStatus | None = None
    inputs: list[TensorSpec] = Field(default_factory=list)
    outputs: list[TensorSpec] = Field(default_factory=list)
