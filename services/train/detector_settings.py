"""Settings of ``fsnet train-detector`` (``FSNET_*`` variables, flags); defaults are the configs' own."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from fsnet.services.train.settings import AnnounceSettings, CategoryMapSettings
from fsnet.shared.config import config_field
from fsnet.shared.detection.config import (
    Backbone,
    CropClassifierTrainConfig,
    DetectorConfig,
    DetectorInput,
    DetectorTrainConfig,
)
from fsnet.shared.settings import DatasetFolders, DeviceName


def _per_stage(name: str, what: str, classifier_name: str | None = None) -> str:
    """A flag's help with each stage's default, read from the two configs (declared there once)."""
    first = getattr(DetectorTrainConfig, name)
    second = getattr(CropClassifierTrainConfig, classifier_name or name)
    return f"{what}; default {first:g} for --stage detector, {second:g} for --stage classifier"


class DetectorTrainSettings(AnnounceSettings, CategoryMapSettings):
    data: DatasetFolders = Field(min_length=1, description="BOP dataset folders to train on")
    out: Path = Field(default=Path("runs/detector"), description="run folder: checkpoints, metrics, plots")
    stage: Literal["detector", "classifier"] = Field(default="detector", description=(
        "detector: the FCOS first stage, from scratch; classifier: the crop classifier that re-scores the boxes "
        "of the trained first stage in --first-stage (docs/detection.md)"))
    first_stage: Path | None = Field(default=None, description=(
        "--stage classifier: the trained first stage, a detector folder or run folder"))
    steps: int | None = Field(default=None, ge=1, description=_per_stage(
        "steps", "total training steps, a resumed run's earlier ones included"))
    batch_size: int | None = Field(default=None, ge=1, le=1024, description=_per_stage(
        "batch_size", "images per step (--stage classifier: frames per step, every crop of each)", "batch_frames"))
    lr: float | None = Field(default=None, gt=0, le=1, description=_per_stage(
        "lr", "AdamW peak learning rate (cosine schedule)"))
    input: DetectorInput = config_field(DetectorConfig, "input", "image channels the detector reads")
    backbone: Backbone = config_field(DetectorConfig, "backbone", "MobileNetV3 trunk, trained from scratch")
    max_side_px: int = config_field(DetectorConfig, "max_side_px", "network input's longer side in pixels")
    seed: int = config_field(DetectorTrainConfig, "seed", "seed of weights, frame order and augmentation")
    resume: bool = Field(default=False, description="continue the run in --out from its last checkpoint")
    device: DeviceName = Field(default="auto", description=(
        "auto, cpu, cuda or cuda:N (--stage detector; the classifier stage runs on the CPU)"))
    workers: int = config_field(DetectorTrainConfig, "workers", "DataLoader processes reading frames beside training")
    checkpoint_every: int = config_field(DetectorTrainConfig, "checkpoint_every", "steps between checkpoints")
    keep_last: int = config_field(DetectorTrainConfig, "keep_last", "checkpoints kept")
    torch_threads: int | None = Field(default=None, ge=1, le=256, description="torch intra-op threads")
    model_name: str = Field(default="detector", description=(
        "announced on fsnet/models/<name> (with --zenoh-connect or --zenoh-listen), as a detector"))

    def stage_error(self) -> str | None:
        """Why the stage and --first-stage do not go together, if they do not (checked when the command runs,
        so that each setting alone stays a valid value of its own)."""
        if (self.stage == "classifier") != (self.first_stage is not None):
            return "--first-stage names the trained first stage, and goes with --stage classifier only"
        return None

    def _given(self, **fields: object) -> dict[str, object]:
        return {name: value for name, value in fields.items() if value is not None}

    def train_config(self) -> DetectorTrainConfig:
        model = DetectorConfig(input=self.input, backbone=self.backbone, max_side_px=self.max_side_px)
        return DetectorTrainConfig(**self._given(steps=self.steps, batch_size=self.batch_size, lr=self.lr),
                                   seed=self.seed, workers=self.workers, checkpoint_every=self.checkpoint_every,
                                   keep_last=self.keep_last, model=model)

    def classifier_config(self) -> CropClassifierTrainConfig:
        return CropClassifierTrainConfig(**self._given(steps=self.steps, batch_frames=self.batch_size, lr=self.lr),
                                         seed=self.seed, workers=self.workers,
                                         checkpoint_every=self.checkpoint_every, keep_last=self.keep_last)
