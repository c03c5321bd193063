"""Training the detector's second stage: the crop classifier, on the boxes of a trained, frozen first stage.

A run folder (``fsnet train-detector --stage classifier --detector PATH --out runs/<name>``)::

    train_config.json     the CropClassifierTrainConfig
    mined.npz             the first stage's boxes on every training frame (frame, xyxy, score), found once
    metrics.csv           step, loss, accuracy, lr, crops/s, wall time
    loss.png              the loss curve
    checkpoints/step-XXXXXX/  a whole two-stage detector folder (the first stage's weights and the
                          classifier's, model.json with both configs), optimiser and train state

The samples are those of shared/detection/config.py's ``CropClassifierTrainConfig``: each step reads
``batch_frames`` frames (in the seeded, resumable order of shared/data/steps.py) and crops every annotated
object, its jittered copies and every box the first stage found there. A resumed run continues with the
exact batches of an uninterrupted one, and refuses another config or another first stage.
"""

from __future__ import annotations

import hashlib
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

import fsnet.shared
from fsnet.shared.bop.frames import BopFrames
from fsnet.shared.bop.reader import ObjectMapping
from fsnet.shared.data.steps import SampleKey, StepBatches
from fsnet.shared.detection.checkpoint import config_from_detector_json, detector_json, load_detector
from fsnet.shared.detection.classifier import attach_classifier
from fsnet.shared.detection.config import CropClassifierTrainConfig
from fsnet.shared.detection.crops import depth_crops
from fsnet.shared.detection.detector import Detector
from fsnet.shared.detection.metrics import box_iou_xyxy
from fsnet.shared.detection.train import restore_run
from fsnet.shared.train.checkpoint import LoadedCheckpoint, SavedCheckpoint, rng_state
from fsnet.shared.train.loop import TRAIN_CONFIG_JSON, RunExistsError, check_new_run, write_run_checkpoint
from fsnet.shared.train.metrics import MetricsLog, plot_losses
from fsnet.shared.train.optimizer import set_learning_rate

log = logging.getLogger(__name__)

MINED_FILE = "mined.npz"


@dataclass(frozen=True)
class MinedBoxes:
    """The first stage's boxes on the ``n_frames`` frames of a run: ``frame`` (M,) int ascending,
    ``boxes_xyxy`` (M, 4), ``scores`` (M,)."""

    frame: np.ndarray
    boxes_xyxy: np.ndarray
    scores: np.ndarray
    first_stage_sha256: str
    n_frames: int

    def of_frame(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.searchsorted(self.frame, [index, index + 1])
        return self.boxes_xyxy[lo:hi], self.scores[lo:hi]


def mine_boxes(detector: Detector, frames: BopFrames, min_score: float, first_stage_sha256: str,
               show_progress: bool = False) -> MinedBoxes:
    """Every box of score >= ``min_score`` the first stage finds on each frame of ``frames``."""
    frame, boxes, scores = [], [], []
    for i in tqdm(range(len(frames)), desc="first-stage boxes", disable=not show_progress, unit="frame"):
        f = frames[i]
        for d in detector.detect(f.rgb, f.depth_m, fx_px=f.meta.intrinsics.fx, min_score=min_score):
            frame.append(i)
            boxes.append(d.bbox_xyxy)
            scores.append(d.score)
    return MinedBoxes(np.asarray(frame, np.int64), np.asarray(boxes, np.float32).reshape(-1, 4),
                      np.asarray(scores, np.float32), first_stage_sha256, len(frames))


def save_mined(path: Path, mined: MinedBoxes) -> None:
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, frame=mined.frame, boxes_xyxy=mined.boxes_xyxy, scores=mined.scores,
             first_stage_sha256=np.array(mined.first_stage_sha256), n_frames=np.array(mined.n_frames))
    tmp.replace(path)


def load_mined(path: Path) -> MinedBoxes:
    with np.load(path, allow_pickle=False) as z:
        return MinedBoxes(z["frame"], z["boxes_xyxy"], z["scores"], str(z["first_stage_sha256"]), int(z["n_frames"]))


class CropSamples(Dataset):
    """A frame's crops and their labels, per :class:`SampleKey` (see the module)."""

    def __init__(self, frames: BopFrames, mined: MinedBoxes, categories: Sequence[str],
                 config: CropClassifierTrainConfig):
        self.frames, self.mined, self.config = frames, mined, config
        self.categories = tuple(categories)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, key: SampleKey) -> tuple[torch.Tensor, torch.Tensor]:
        cfg = self.config
        frame = self.frames[key.frame]
        generator = torch.Generator().manual_seed(key.augment_seed if key.augment_seed is not None else key.frame)
        gt = [o for o in frame.meta.objects if o.bbox_xyxy is not None and o.visible_pixels >= cfg.min_visible_pixels]
        gt_boxes = np.array([o.bbox_xyxy for o in gt], np.float32).reshape(-1, 4)
        gt_labels = [self.categories.index(o.category) for o in gt]
        boxes, labels = [gt_boxes], list(gt_labels)
        for _ in range(cfg.jitters - 1):
            boxes.append(_jittered(gt_boxes, cfg, generator))
            labels += gt_labels
        found, _ = self.mined.of_frame(key.frame)
        if len(found):
            iou = box_iou_xyxy(found, gt_boxes) if len(gt) else np.zeros((len(found), 0))
            best = iou.max(axis=1) if len(gt) else np.zeros(len(found))
            positive, background = best >= cfg.positive_iou, best < cfg.background_iou
            boxes.append(found[positive | background])
            labels += [gt_labels[int(iou[k].argmax())] if positive[k] else len(self.categories)
                       for k in range(len(found)) if positive[k] or background[k]]
        crops = depth_crops(frame.depth_m, np.concatenate(boxes), frame.meta.intrinsics.fx, cfg.model)
        flip = torch.rand(len(crops), generator=generator) < cfg.flip_probability
        crops[flip] = crops[flip].flip(-1)
        noise = torch.randn(crops[:, 0].shape, generator=generator) * cfg.depth_noise
        crops[:, 0] += noise * crops[:, 1]
        return crops, torch.tensor(labels, dtype=torch.int64)


def _jittered(boxes: np.ndarray, cfg: CropClassifierTrainConfig, generator: torch.Generator) -> np.ndarray:
    n = len(boxes)
    shift = (torch.rand((n, 2), generator=generator).numpy() * 2 - 1) * cfg.jitter_shift
    low, high = math.log(cfg.jitter_scale[0]), math.log(cfg.jitter_scale[1])
    scale = np.exp(low + (high - low) * torch.rand((n, 1), generator=generator).numpy())
    size = boxes[:, 2:] - boxes[:, :2]
    centre = (boxes[:, :2] + boxes[:, 2:]) / 2 + shift * size
    return np.concatenate([centre - scale * size / 2, centre + scale * size / 2], axis=1).astype(np.float32)


def collate(samples: list[tuple[torch.Tensor, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.cat([s[0] for s in samples]), torch.cat([s[1] for s in samples])


@dataclass(frozen=True)
class ClassifierTrainResult:
    step: int
    final_loss: float
    crops_per_s: float
    last_checkpoint: SavedCheckpoint | None


class CropClassifierTrainer:
    """One second-stage run in ``run_dir``: the classifier of ``config`` on the frames of ``folders``, over
    the frozen first stage in ``first_stage`` (a detector folder or run folder). It runs on the CPU: the
    crops are cut where the frames are read, and a default run takes about 20 minutes there."""

    def __init__(self, config: CropClassifierTrainConfig, first_stage: Path, folders: Sequence[Path], run_dir: Path,
                 *, resume: bool = False, category_map: dict[int, ObjectMapping] | None = None,
                 on_checkpoint: Callable[[SavedCheckpoint], None] | None = None, show_progress: bool = True):
        self.config, self.run_dir = config, Path(run_dir)
        self.on_checkpoint, self.show_progress = on_checkpoint, show_progress
        if not resume:
            check_new_run(self.run_dir)
        self.model, description = load_detector(first_stage)
        if "classifier" in description:
            raise ValueError(f"{first_stage} already has a second stage: train the classifier over a first stage "
                             "(fsnet train-detector --stage detector)")
        self.first_config = config_from_detector_json(description, str(first_stage))
        if config.model.categories != self.first_config.categories:
            raise ValueError(f"the classifier's categories {list(config.model.categories)} are not the first "
                             f"stage's {list(self.first_config.categories)}")
        self.first_stage = str(first_stage)
        self.first_sha = _first_stage_sha256(self.model)
        self.model.requires_grad_(False)
        torch.manual_seed(config.seed)
        self.classifier = attach_classifier(self.model, config.model)
        self.optimizer = torch.optim.AdamW(self.classifier.parameters(), lr=config.lr,
                                           weight_decay=config.weight_decay)
        self.frames = BopFrames(list(folders), category_map, colour=self.first_config.input != "depth")
        self.step = 0
        self.last_checkpoint: SavedCheckpoint | None = None
        if resume:
            self._resume()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / TRAIN_CONFIG_JSON).write_text(config.to_json() + "\n")
        self.mined = self._mined(Detector(self.model, description, self.first_stage))
        self.metrics = MetricsLog(self.run_dir, resume_step=self.step)

    def _mined(self, first: Detector) -> MinedBoxes:
        path = self.run_dir / MINED_FILE
        if path.is_file():
            mined = load_mined(path)
            if mined.first_stage_sha256 == self.first_sha and mined.n_frames == len(self.frames):
                return mined
            raise RunExistsError(f"{path} holds the boxes of another first stage or other frames: choose a new --out")
        self.model.eval()
        mined = mine_boxes(first, self.frames, self.config.mine_min_score, self.first_sha, self.show_progress)
        save_mined(path, mined)
        return mined

    def _resume(self) -> None:
        def same_first_stage(ckpt: LoadedCheckpoint) -> None:
            if ckpt.train_state.get("first_stage_sha256") != self.first_sha:
                raise RunExistsError(f"{self.run_dir} was trained over another first stage than {self.first_stage}")
        self.step = restore_run(self.run_dir, self.config, self.model, self.optimizer, "classifier",
                                check=same_first_stage)

    def run(self, stop: threading.Event | None = None) -> ClassifierTrainResult:
        stop = stop or threading.Event()
        cfg = self.config
        samples = CropSamples(self.frames, self.mined, self.first_config.categories, cfg)
        batches = StepBatches(len(self.frames), cfg.batch_frames, cfg.steps, cfg.seed, start_step=self.step)
        # The loader draws its workers' base seed from its own generator, not the global one, which
        # the classifier's dropout uses: a resumed run must continue that stream where the checkpoint left it.
        loader = DataLoader(samples, batch_sampler=batches, collate_fn=collate, num_workers=cfg.workers,
                            prefetch_factor=4 if cfg.workers else None,
                            generator=torch.Generator().manual_seed(cfg.seed))
        self.classifier.train()
        loss_fn = torch.nn.CrossEntropyLoss(label_smoothing=cfg.label_smoothing)
        bar = tqdm(total=cfg.steps, initial=self.step, disable=not self.show_progress, unit="step", dynamic_ncols=True)
        window = {"crops": 0, "correct": 0, "start": time.perf_counter()}
        total_crops, run_start, loss_value = 0, time.perf_counter(), math.nan
        for crops, labels in loader:
            if stop.is_set():
                break
            lr = cfg.lr_at(self.step)
            set_learning_rate(self.optimizer, lr)
            logits = self.classifier(crops)
            loss = loss_fn(logits, labels)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            self.step += 1
            loss_value = float(loss.detach())
            window["crops"] += len(labels)
            window["correct"] += int((logits.detach().argmax(dim=1) == labels).sum())
            total_crops += len(labels)
            bar.update(1)
            if self.step % cfg.log_every == 0 or self.step == cfg.steps:
                elapsed = time.perf_counter() - window["start"]
                rate = window["crops"] / elapsed if elapsed > 0 else math.nan
                self.metrics.append({"step": self.step, "loss": loss_value,
                                     "train_accuracy": window["correct"] / max(1, window["crops"]), "lr": lr,
                                     "crops_per_s": rate, "wall_time": time.time()})
                if self.step % (cfg.log_every * 10) == 0:
                    plot_losses(self.run_dir, self.metrics.read())
                bar.set_postfix(loss=f"{loss_value:.4f}", crops_s=f"{rate:.0f}")
                window = {"crops": 0, "correct": 0, "start": time.perf_counter()}
            if self.step % cfg.checkpoint_every == 0:
                self.checkpoint()
        bar.close()
        if self.last_checkpoint is None or self.last_checkpoint.step != self.step:
            self.checkpoint()
        elapsed = time.perf_counter() - run_start
        return ClassifierTrainResult(self.step, loss_value, total_crops / elapsed if elapsed > 0 else math.nan,
                                     self.last_checkpoint)

    def checkpoint(self) -> SavedCheckpoint | None:
        train_state = {"rng": rng_state({}), "config": self.config.to_dict(), "first_stage_sha256": self.first_sha,
                       "code_version": fsnet.shared.__version__}
        description = detector_json(self.first_config, self.config.model, step=self.step, run=self.run_dir.name,
                                    first_stage=self.first_stage, first_stage_sha256=self.first_sha)
        saved = write_run_checkpoint(self.run_dir, self.step, self.model, description, self.optimizer, train_state,
                                     self.config.keep_last, self.metrics, self.on_checkpoint)
        if saved is not None:
            self.last_checkpoint = saved
        return saved


def _first_stage_sha256(model: torch.nn.Module) -> str:
    """A digest of the first stage's weights (names and bytes), whichever folder they came from."""
    digest = hashlib.sha256()
    for name, tensor in model.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().contiguous().numpy().tobytes())
    return digest.hexdigest()

