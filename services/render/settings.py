"""Settings of ``fsnet render`` and ``fsnet dataset`` (``FSNET_*`` variables, matching flags)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import NoDecode

from fsnet.shared.categories import Category, parse_categories
from fsnet.shared.messages import REAL275_INTRINSICS, Intrinsics
from fsnet.shared.messages.keys import check_key_chunk
from fsnet.shared.settings import FsnetSettings
from fsnet.shared.transport.settings import ZenohSettings

if TYPE_CHECKING:
    from fsnet.shared.render import DepthNoiseConfig, SceneConfig

# fsnet.shared.render and fsnet.shared.bop load pyrender, numba and torch: they are imported where they are
# used, because `fsnet --help` builds every command's flags from the classes here.


class SceneSettings(FsnetSettings):
    """What the rendered frames show: shared by the stream and the dataset writer."""

    seed: int = Field(default=0, ge=0, lt=2 ** 32, description="master seed; with --worker, fixes all frames")
    split: Literal["train", "test"] = Field(default="train", description="procedural instance split")
    categories: Annotated[tuple[Category, ...], NoDecode] = Field(
        default=parse_categories(None), description="object categories, comma-separated")
    meshes: Path | None = Field(default=None,
                                description="user meshes: DIR/<category>/*.{obj,ply,glb,gltf,stl}")
    mesh_units: Literal["m", "cm", "mm", "auto"] = Field(default="auto",
                                                         description="units of the user meshes")
    instances_per_category: int = Field(default=1000, ge=1, description="procedural instances per category")
    min_objects: int = Field(default=1, ge=1, le=64, description="fewest objects per scene")
    max_objects: int = Field(default=5, ge=1, le=64, description="most objects per scene")
    max_distractors: int = Field(default=2, ge=0, le=16, description="most clutter shapes per scene")
    stable_pose_probability: float = Field(default=0.0, ge=0.0, le=1.0, description=(
        "chance that an object rests in one of its stable poses (on its side, back, upside down...: trimesh's "
        "compute_stable_poses, by their probabilities) instead of standing upright (docs/rendering.md)"))
    touching_probability: float = Field(default=0.0, ge=0.0, le=1.0, description=(
        "chance that an object after the first is placed touching one already on the table (convex footprints "
        "0.5-1 mm apart) instead of 1 cm clear of all; as usual where it cannot (docs/rendering.md)"))
    min_distance_m: float = Field(default=0.4, gt=0.1, le=20.0, description="nearest camera distance, m")
    max_distance_m: float = Field(default=1.2, gt=0.1, le=20.0, description="farthest camera distance, m")
    width: int = Field(default=REAL275_INTRINSICS.width, ge=16, le=4096, description="image width, pixels")
    height: int = Field(default=REAL275_INTRINSICS.height, ge=16, le=4096, description="image height, pixels")
    fx: float | None = Field(default=None, description="focal length x, pixels (default: REAL275 scaled)")
    fy: float | None = Field(default=None, description="focal length y, pixels (default: REAL275 scaled)")
    cx: float | None = Field(default=None, description="principal point x, pixels (default: REAL275 scaled)")
    cy: float | None = Field(default=None, description="principal point y, pixels (default: REAL275 scaled)")
    depth_noise: bool = Field(default=True, description="apply the depth sensor model (docs/rendering.md)")
    handle_min_pixels: int = Field(default=10, ge=1,
                                   description="visible handle pixels for a mug handle to count")

    @field_validator("categories", mode="before")
    @classmethod
    def _parse_categories(cls, value: object) -> object:
        if isinstance(value, str):
            return parse_categories(value)
        return value

    @field_validator("meshes")
    @classmethod
    def _meshes_exist(cls, value: Path | None) -> Path | None:
        if value is not None and not value.is_dir():
            raise ValueError(f"mesh folder {str(value)!r} does not exist")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> SceneSettings:
        if self.min_objects > self.max_objects:
            raise ValueError(f"min_objects {self.min_objects} > max_objects {self.max_objects}")
        if self.min_distance_m > self.max_distance_m:
            raise ValueError(f"min_distance_m {self.min_distance_m} > max_distance_m {self.max_distance_m}")
        from fsnet.shared.render.intrinsics import check_render_intrinsics

        try:
            check_render_intrinsics(self.intrinsics())
        except ValueError as e:
            raise ValueError(f"camera intrinsics: {e}") from None
        return self

    def intrinsics(self) -> Intrinsics:
        """The camera: REAL275 scaled to width x height, with any of fx, fy, cx, cy replaced."""
        from fsnet.shared.render.intrinsics import scaled_intrinsics

        base = scaled_intrinsics(REAL275_INTRINSICS, self.width, self.height)
        given = {k: v for k, v in (("fx", self.fx), ("fy", self.fy), ("cx", self.cx), ("cy", self.cy))
                 if v is not None}
        return Intrinsics(**{**base.model_dump(), **given})

    def scene_config(self) -> SceneConfig:
        from fsnet.shared.render import SceneConfig

        return SceneConfig(objects=(self.min_objects, self.max_objects),
                           distractors=(0, self.max_distractors),
                           camera_distance_m=(self.min_distance_m, self.max_distance_m),
                           stable_pose_probability=self.stable_pose_probability,
                           touching_probability=self.touching_probability)

    def noise_config(self) -> DepthNoiseConfig | None:
        from fsnet.shared.render import DepthNoiseConfig

        return DepthNoiseConfig() if self.depth_noise else None

    def generation_record(self) -> dict[str, Any]:
        """Everything of these settings that decides frame content, as JSON values."""
        return self.model_dump(mode="json", include=set(SceneSettings.model_fields))

    @classmethod
    def generation_defaults(cls) -> dict[str, Any]:
        """The record of the defaults. A setting added later defaults to what the older code did (as
        ``stable_pose_probability = 0`` does), so a split recorded without it resumes at its default."""
        return SceneSettings.model_construct().generation_record()


class RenderSettings(SceneSettings, ZenohSettings):
    """``fsnet render``: a worker streaming frames on ``fsnet/frames/<source>``."""

    source: str = Field(default="render-0", description="source id: the last chunk of the frames key")
    worker: int = Field(default=0, ge=0, lt=2 ** 32, description="worker index: distinct frames per worker")
    fps: float = Field(default=0.0, ge=0.0, le=1000.0, description="target frames per second, 0: unpaced")
    frames: int | None = Field(default=None, ge=1, description="frames to publish, default: no limit")
    views_per_scene: int = Field(default=4, ge=1, le=1000, description="consecutive frames showing one scene")
    mesh_cache_size: int = Field(default=128, ge=1, description="meshes kept uploaded in the renderer")
    log_every_s: float = Field(default=5.0, gt=0.0, description="interval of the frames/s log line")

    @field_validator("source")
    @classmethod
    def _source_key(cls, value: str) -> str:
        return check_key_chunk(value, "source")


class DatasetSettings(SceneSettings):
    """``fsnet dataset``: a BOP dataset of one split on disk."""

    out: Path = Field(description="dataset folder (created; a second run resumes it)")
    scenes: int = Field(default=10, ge=1, description="scenes in the split")
    frames_per_scene: int = Field(default=10, ge=1, le=100000, description="views of each scene")
    depth_scale_mm: float = Field(default=0.1, gt=0.0, le=10.0, description="millimetres per depth PNG unit")
    contact_sheet: bool = Field(default=False, description="also write contact_sheet_<split>.png")

    @field_validator("out")
    @classmethod
    def _out_is_a_folder(cls, value: Path) -> Path:
        if value.exists() and not value.is_dir():
            raise ValueError(f"{str(value)!r} exists and is not a folder")
        from fsnet.shared.bop.writer import check_folder

        check_folder(value)  # before any progress bar; the writer checks again when it claims the folder
        return value


__all__ = ["DatasetSettings", "RenderSettings", "SceneSettings"]
