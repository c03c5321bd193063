"""Typed training configuration, saved as ``train_config.json`` in every run folder."""

from __future__ import annotations

import dataclasses
import enum
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from shared.augment.pipeline import AugmentConfig
from shared.data.samples import SampleConfig


@dataclass(frozen=True)
class OptimConfig:
    """Adam with a step schedule, the paper's optimiser (FS-Net: lr 1e-3, divided by 4 every 10 epochs).

    The learning rate at step s is ``lr * min(1, (s + 1) / warmup_steps) * lr_decay ** (s // lr_decay_every)``.
    """

    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.99)
    weight_decay: float = 0.0
    lr_decay: float = 0.25
    lr_decay_every: int = 10_000
    warmup_steps: int = 100
    grad_clip_norm: float = 5.0  # 0 disables clipping

    def lr_at(self, step: int) -> float:
        warm = min(1.0, (step + 1) / self.warmup_steps) if self.warmup_steps > 0 else 1.0
        return self.lr * warm * self.lr_decay ** (step // max(1, self.lr_decay_every))


@dataclass(frozen=True)
class TrainConfig:
    """Everything about a training run except the network (that is the model config)."""

    steps: int = 1000
    batch_size: int = 32
    seed: int = 0
    device: str = "auto"
    bf16: bool = False  # bf16 autocast on CUDA; ignored on the CPU
    checkpoint_every: int = 500
    keep_last: int = 3
    log_every: int = 10
    val_every: int = 0  # 0: no periodic validation
    val_objects: int = 256
    stream_timeout_s: float = 60.0  # how long to wait for the first frames of a live stream
    optim: OptimConfig = field(default_factory=OptimConfig)
    sample: SampleConfig = field(default_factory=SampleConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.keep_last < 1:
            raise ValueError(f"TrainConfig.keep_last must be >= 1, got {self.keep_last}")

    def to_dict(self) -> dict[str, Any]:
        return jsonable(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


def jsonable(value: Any) -> Any:
    """Nested dataclasses, mappings, tuples and enums as plain JSON values (for saving configs)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, enum.Enum):
        return value.value
    return value
