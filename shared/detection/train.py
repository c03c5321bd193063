"""Training the detector on rendered frames: the pose trainer's habits, for a torchvision FCOS.

A run folder (``fsnet train-detector --out runs/<name>``)::

    train_config.json     the DetectorTrainConfig (network, augmentation, schedule)
    metrics.csv           step, loss and its terms, lr, images/s, unlabelled small objects, wall time
    loss.png              the loss curves
    checkpoints/step-XXXXXX/  model.safetensors + model.json (a detector folder), optimizer, train state

Frames are read from disk per sample by DataLoader workers (shared/detection/data.py), so memory does
not grow with the dataset. A resumed run (``resume=True``) continues from the newest checkpoint with
the same batches and augmentations the uninterrupted run would have drawn; it refuses a config that
differs from the saved one.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

import fsnet.shared
from fsnet.shared.bop.reader import ObjectMapping
from fsnet.shared.config import Config
from fsnet.shared.data.steps import StepBatches
from fsnet.shared.detection.checkpoint import config_from_detector_json, detector_json
from fsnet.shared.detection.config import DetectorTrainConfig
from fsnet.shared.detection.data import DetectionFrames, collate
from fsnet.shared.detection.model import build_detector
from fsnet.shared.train.checkpoint import (
    LoadedCheckpoint,
    SavedCheckpoint,
    latest_checkpoint,
    load_checkpoint,
    rng_state,
    set_rng_state,
)
from fsnet.shared.train.loop import TRAIN_CONFIG_JSON, RunExistsError, check_new_run, write_run_checkpoint
from fsnet.shared.train.metrics import MetricsLog, plot_losses
from fsnet.shared.train.optimizer import set_learning_rate

log = logging.getLogger(__name__)

#: What a resumed run of either stage may change: how long it runs (the cosine stretches to the new end)
#: and how it logs, reads and saves. Everything else would make the resumed run another run.
FREE_ON_RESUME = ("steps", "workers", "checkpoint_every", "keep_last", "log_every")


def restore_run(run_dir: Path, config: Config, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                what: str, *, map_location: str | torch.device = "cpu",
                check: Callable[[LoadedCheckpoint], None] | None = None) -> int:
    """Continue a detector run (either stage) from its newest checkpoint: the weights, optimiser and RNG
    states are restored and its step returned (0 when it has none yet).

    Raises:
        RunExistsError: the run was saved with another config (but for :data:`FREE_ON_RESUME`), or
            ``check`` refused the checkpoint.
    """
    latest = latest_checkpoint(run_dir)
    if latest is None:
        return 0
    ckpt = load_checkpoint(latest, map_location=map_location)
    saved = ckpt.train_state.get("config")
    free = dict.fromkeys(FREE_ON_RESUME)
    if not isinstance(saved, dict) or {**saved, **free} != {**config.to_dict(), **free}:
        raise RunExistsError(f"{run_dir} holds a {what} run with another configuration (its {TRAIN_CONFIG_JSON}): "
                             "resume it with the same settings, or choose a new --out")
    config_from_detector_json(ckpt.model_json, str(latest))
    if check is not None:
        check(ckpt)
    model.load_state_dict(ckpt.model_state, strict=True)
    if ckpt.optimizer_state is not None:
        optimizer.load_state_dict(ckpt.optimizer_state)
    set_rng_state(ckpt.train_state["rng"], {})
    log.info("resumed %s at step %d", latest, ckpt.step)
    return ckpt.step


@dataclass(frozen=True)
class DetectorTrainResult:
    step: int
    final_loss: float
    images_per_s: float
    last_checkpoint: SavedCheckpoint | None
    checkpoint_failures: int


class DetectorTrainer:
    """One detector run in ``run_dir`` over the frames of ``folders``.

    Args:
        on_checkpoint: called with every checkpoint written (announcements); its errors are logged.
    """

    def __init__(self, config: DetectorTrainConfig, folders: Sequence[Path], run_dir: Path, *,
                 resume: bool = False, device: str | torch.device = "cpu",
                 category_map: dict[int, ObjectMapping] | None = None,
                 on_checkpoint: Callable[[SavedCheckpoint], None] | None = None, show_progress: bool = True):
        self.config = config
        self.run_dir = Path(run_dir)
        self.device = torch.device(device)
        self.on_checkpoint = on_checkpoint
        self.show_progress = show_progress
        if not resume:
            check_new_run(self.run_dir)
        self.frames = DetectionFrames(folders, config, category_map)
        torch.manual_seed(config.seed)
        self.model = build_detector(config.model).to(self.device)
        self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        self.step = 0
        self.last_checkpoint: SavedCheckpoint | None = None
        self.checkpoint_failures = 0
        if resume:
            self._resume()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / TRAIN_CONFIG_JSON).write_text(config.to_json() + "\n")
        self.metrics = MetricsLog(self.run_dir, resume_step=self.step)

    def _resume(self) -> None:
        self.step = restore_run(self.run_dir, self.config, self.model, self.optimizer, "detector",
                                map_location=self.device)

    def _loader(self) -> DataLoader:
        cfg = self.config
        batches = StepBatches(len(self.frames), cfg.batch_size, cfg.steps, cfg.seed, start_step=self.step)
        return DataLoader(self.frames, batch_sampler=batches, collate_fn=collate, num_workers=cfg.workers,
                          persistent_workers=False, prefetch_factor=4 if cfg.workers else None)

    def run(self, stop: threading.Event | None = None) -> DetectorTrainResult:
        stop = stop or threading.Event()
        cfg = self.config
        self.model.train()
        bar = tqdm(total=cfg.steps, initial=self.step, disable=not self.show_progress, unit="step",
                   dynamic_ncols=True)
        window_images, window_small, window_start = 0, 0, time.perf_counter()
        total_images, run_start, loss_value = 0, time.perf_counter(), math.nan
        for images, targets, small in self._loader():
            if stop.is_set():
                break
            lr = cfg.lr_at(self.step)
            set_learning_rate(self.optimizer, lr)
            losses = self._train_step(images, targets)
            self.step += 1
            window_images += len(images)
            total_images += len(images)
            window_small += small
            loss_value = float(sum(losses.values()))
            bar.update(1)
            if self.step % cfg.log_every == 0 or self.step == cfg.steps:
                elapsed = time.perf_counter() - window_start
                rate = window_images / elapsed if elapsed > 0 else math.nan
                self._log(losses, lr, rate, window_small)
                bar.set_postfix(loss=f"{loss_value:.4f}", images_s=f"{rate:.1f}")
                window_images, window_small, window_start = 0, 0, time.perf_counter()
            if self.step % cfg.checkpoint_every == 0:
                self.checkpoint()
        bar.close()
        if self.last_checkpoint is None or self.last_checkpoint.step != self.step:
            self.checkpoint()
        elapsed = time.perf_counter() - run_start
        return DetectorTrainResult(step=self.step, final_loss=loss_value,
                                   images_per_s=total_images / elapsed if elapsed > 0 else math.nan,
                                   last_checkpoint=self.last_checkpoint, checkpoint_failures=self.checkpoint_failures)

    def _train_step(self, images: list[torch.Tensor], targets: list[dict[str, torch.Tensor]]
                    ) -> dict[str, torch.Tensor]:
        images = [i.to(self.device, non_blocking=True) for i in images]
        targets = [{k: v.to(self.device, non_blocking=True) for k, v in t.items()} for t in targets]
        losses = self.model(images, targets)
        total = sum(losses.values())
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip_norm)
        self.optimizer.step()
        return {k: v.detach() for k, v in losses.items()}

    def _log(self, losses: dict[str, torch.Tensor], lr: float, images_per_s: float, small: int) -> None:
        row: dict[str, float | int | str] = {"step": self.step, "loss": float(sum(losses.values()))}
        row.update({f"loss_{k}": float(v) for k, v in losses.items()})
        row.update({"lr": lr, "images_per_s": images_per_s, "unlabelled_small": small, "wall_time": time.time()})
        self.metrics.append(row)
        if self.step % (self.config.log_every * 10) == 0:
            plot_losses(self.run_dir, self.metrics.read())

    def checkpoint(self) -> SavedCheckpoint | None:
        """Write a checkpoint atomically; a failed write is logged and counted, and training goes on."""
        train_state = {"rng": rng_state({}), "config": self.config.to_dict(),
                       "code_version": fsnet.shared.__version__}
        description = detector_json(self.config.model, step=self.step, run=self.run_dir.name)
        saved = write_run_checkpoint(self.run_dir, self.step, self.model, description, self.optimizer, train_state,
                                     self.config.keep_last, self.metrics, self.on_checkpoint)
        if saved is None:
            self.checkpoint_failures += 1
        else:
            self.last_checkpoint = saved
        return saved
