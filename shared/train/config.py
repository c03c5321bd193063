"""Typed training configuration, saved as ``train_config.json`` in every run folder.

``TrainConfig.load(run_dir / "train_config.json")`` reads one back into the class that wrote it
(shared/config.py: every field typed and in its declared range).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from fsnet.shared.augment.pipeline import AugmentConfig
from fsnet.shared.config import Config, bounded
from fsnet.shared.data.samples import SampleConfig


@dataclass(frozen=True)
class OptimConfig(Config):
    """Adam with a step schedule, the paper's optimiser (FS-Net: lr 1e-3, divided by 4 every 10 epochs).

    The learning rate at step s is ``lr * min(1, (s + 1) / warmup_steps) * lr_decay ** (s // lr_decay_every)``,
    times ``rotation_lr_scale`` for the rotation head and ``residual_lr_scale`` for the residual network
    (translation and size). The public FS-Net code scales them by 20 and 10.
    """

    lr: float = bounded(1e-3, gt=0)
    betas: tuple[float, float] = bounded((0.9, 0.99), ge=0, lt=1)
    weight_decay: float = bounded(0.0, ge=0)
    lr_decay: float = bounded(0.25, gt=0)
    lr_decay_every: int = bounded(10_000, ge=1)
    warmup_steps: int = bounded(100, ge=0)
    grad_clip_norm: float = bounded(5.0, ge=0)  # 0 disables clipping
    rotation_lr_scale: float = bounded(1.0, gt=0)
    residual_lr_scale: float = bounded(1.0, gt=0)

    def lr_at(self, step: int) -> float:
        warm = min(1.0, (step + 1) / self.warmup_steps) if self.warmup_steps > 0 else 1.0
        return self.lr * warm * self.lr_decay ** (step // self.lr_decay_every)


@dataclass(frozen=True)
class TrainConfig(Config):
    """Everything about a training run except the network (that is the model config)."""

    steps: int = bounded(1000, ge=1)
    batch_size: int = bounded(32, ge=1)
    seed: int = 0
    device: str = "auto"
    bf16: bool = False  # bf16 autocast on CUDA; ignored on the CPU
    # The points the pose heads train on: the ground-truth object points (teacher forcing), or those the
    # segmentation head marks, as at test time and in the public code (docs/model.md, "Training recipe").
    head_mask: Literal["ground_truth", "predicted"] = "ground_truth"
    checkpoint_every: int = bounded(500, ge=1)
    keep_last: int = bounded(3, ge=1)
    log_every: int = bounded(10, ge=1)
    val_every: int = bounded(0, ge=0)  # 0: no periodic validation
    val_objects: int = bounded(256, ge=1)
    stream_timeout_s: float = bounded(60.0, gt=0)  # how long to wait for the first frames of a live stream
    optim: OptimConfig = field(default_factory=OptimConfig)
    sample: SampleConfig = field(default_factory=SampleConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
