"""The answers of the inference server's operations endpoints: health, and the served models' metadata.

HTTP only (no zenoh key carries them); here, not in services/infer/, so that a client reads them as the same
classes the server writes (shared/client/).
"""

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


class DetectorMetadata(BaseModel):
    """The 2D detector that finds objects for requests without detections."""

    enabled: bool = Field(description="false: the server runs no detector (--detector none)")
    ready: bool
    version: str | None = None
    input: str | None = Field(default=None, description="image channels it reads: rgb, depth or rgbd")
    max_side_px: int | None = None
    stages: int | None = Field(default=None, description=(
        "1: FCOS alone; 2: FCOS and the crop classifier that re-scores its boxes (docs/detection.md)"))
    categories: list[str] = Field(default_factory=list)
    origin: str | None = Field(default=None, description="folder it was loaded from")
    last_load: LoadStatus | None = Field(default=None, description=(
        "the latest load attempt; ok false means the previous detector (if any) is still served"))
