"""Settings of ``fsnet replay`` (``FSNET_*`` variables, matching flags)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import NoDecode

from fsnet.shared.bop.settings import CategoryMapSettings
from fsnet.shared.messages.keys import check_key_chunk
from fsnet.shared.transport.settings import ZenohSettings


class ReplaySettings(ZenohSettings, CategoryMapSettings):
    """``fsnet replay``: a BOP dataset's frames on ``fsnet/frames/<source>``, as a camera streams them."""

    source: str = Field(default="replay", description="camera id: the last chunk of the frames key (fsnet serve "
                                                      "answers on fsnet/poses/<source>)")
    fps: float = Field(default=30.0, ge=0.0, le=1000.0, description=(
        "frames per second, paced on the monotonic clock (a frame whose slot passed is skipped as late); "
        "0: as fast as possible"))
    labels: bool = Field(default=True, description=(
        "send the dataset's annotations and instance masks; --no-labels: none, as a camera's frames (fsnet serve "
        "--subscribe runs its detector on them)"))
    scene: Annotated[list[int], NoDecode] = Field(default_factory=list, description=(
        "replay only this scene (its id: 1 for REAL275's scene_1); repeated, these scenes in the order given; "
        "default: every scene of the folder"))
    loop: bool = Field(default=False, description="start again from the first frame after the last, until "
                                                  "--max-frames or Ctrl-C")
    max_frames: int | None = Field(default=None, ge=1, description=(
        "replay only the first N frames (of the sequence repeated, with --loop), sent or skipped"))
    wait_for_subscriber: bool = Field(default=True, description=(
        "before the first frame, wait until something subscribes to the frames key (off: start at once, "
        "as a camera does)"))

    @field_validator("source")
    @classmethod
    def _source_key(cls, value: str) -> str:
        return check_key_chunk(value, "source")

    @field_validator("scene", mode="before")
    @classmethod
    def _split_scenes(cls, value: object) -> object:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("scene")
    @classmethod
    def _scene_ids(cls, value: list[int]) -> list[int]:
        if any(s < 0 for s in value):
            raise ValueError(f"scene ids are >= 0, got {value}")
        return value


__all__ = ["ReplaySettings"]
