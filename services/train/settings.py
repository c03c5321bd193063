"""Settings of the training service (``FSNET_*`` variables, ``fsnet train`` flags)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator

from fsnet.shared.bop.settings import CategoryMapSettings
from fsnet.shared.messages.keys import check_key_chunk
from fsnet.shared.security import SigningKey
from fsnet.shared.settings import DatasetFolders, DeviceName
from fsnet.shared.transport.settings import ZenohSettings


class AnnounceSettings(ZenohSettings):
    """What a trainer needs to announce its checkpoints on zenoh (both trainers share it)."""

    model_name: str = Field(default="fsnet", description="announced on fsnet/models/<name>")
    model_signing_key: SecretStr | None = Field(default=None, description=(
        "base64 Ed25519 private key that signs model announcements (make a pair with fsnet keygen); "
        "unset: announcements go out unsigned, and servers refuse them"))
    announce_grace_s: float = Field(default=10.0, ge=0, le=3600, description=(
        "after the last announcement, keep answering weights queries this long before exiting, so the final "
        "checkpoint reaches the servers"))

    @field_validator("model_name")
    @classmethod
    def _key_chunk(cls, value: str) -> str:
        return check_key_chunk(value, "model name")

    @field_validator("model_signing_key")
    @classmethod
    def _signing_key(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None:
            SigningKey.from_base64(value.get_secret_value())
        return value

    @property
    def signing_key(self) -> SigningKey | None:
        return SigningKey.from_base64(self.model_signing_key.get_secret_value()) if self.model_signing_key else None


class TrainSettings(AnnounceSettings, CategoryMapSettings):
    preset: Literal["cpu", "paper"] = Field(default="cpu", description="network preset")
    out: Path = Field(default=Path("runs/train"), description="run folder: checkpoints, metrics, plots")
    data: DatasetFolders = Field(default_factory=list, description=(
        "BOP dataset folders to train on, streamed from disk (docs/training.md)"))
    workers: int = Field(default=1, ge=0, le=64, description=(
        "DataLoader processes reading --data frames beside training (0: on the training thread)"))
    val_data: Path | None = Field(default=None, description="BOP dataset folder for periodic validation")
    subscribe: str | None = Field(default=None, description="zenoh key of live frames, e.g. fsnet/frames/**")
    steps: int = Field(default=1000, ge=1, description="total training steps, a resumed run's earlier ones included")
    batch_size: int | None = Field(default=None, ge=1, description="objects per step (default: the preset's)")
    lr: float | None = Field(default=None, gt=0, le=1.0, description=(
        "peak learning rate (default: the preset's; with --init-from, its fine-tuning rate, docs/training.md)"))
    lr_decay_every: int | None = Field(default=None, ge=1, description=(
        "steps between learning-rate drops (default: the preset's)"))
    device: DeviceName = Field(default="auto", description="auto, cpu, cuda or cuda:N")
    bf16: bool = Field(default=False, description="bf16 autocast on CUDA")
    seed: int = Field(default=0, ge=0, description="seed of weights, sampling and augmentation")
    resume: bool = Field(default=False, description="continue the run in --out from its last checkpoint")
    init_from: Path | None = Field(default=None, description="start from this checkpoint's weights")
    gate_data: Path | None = Field(default=None, description=(
        "BOP folder of validation frames for gated promotion: a checkpoint is announced only when it scores at "
        "least as well as the served model on them (docs/training.md)"))
    gate_baseline: Path | None = Field(default=None, description=(
        "the model the servers serve when the run starts, the gate's first bar (default: --init-from; neither: "
        "the first checkpoint is promoted)"))
    gate_objects: int = Field(default=96, ge=1, le=100_000, description="validation objects the gate scores")
    checkpoint_every: int = Field(default=500, ge=1, description="steps between checkpoints")
    keep_last: int = Field(default=3, ge=1, description="checkpoints kept")
    val_every: int = Field(default=0, ge=0, description="steps between validations on --val-data, 0: never")
    replay_frames: int = Field(default=256, ge=1, description="frames held for a live stream")
    stream_timeout_s: float = Field(default=60.0, gt=0, description=(
        "longest wait for the first frames of a live stream"))
    torch_threads: int | None = Field(default=None, ge=1, le=256, description=(
        "torch intra-op threads; on a small CPU shared with renderers 1 is fastest (docs/training.md)"))

    @field_validator("val_data", "init_from", "gate_data", "gate_baseline")
    @classmethod
    def _paths_exist(cls, value: Path | None) -> Path | None:
        if value is not None and not value.exists():
            raise ValueError(f"{str(value)!r} does not exist")
        return value

    @model_validator(mode="after")
    def _has_a_source(self) -> TrainSettings:
        if not self.data and self.subscribe is None and not (self.zenoh_connect or self.zenoh_listen):
            raise ValueError("no training data: give --data DIR and/or --subscribe KEYEXPR with --zenoh-connect")
        return self
