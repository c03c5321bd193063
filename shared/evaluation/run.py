"""``fsnet eval``: a checkpoint, a BOP dataset, the served inference path, and the report.

Estimates go through exactly what ``fsnet serve`` runs (shared/inference: the training crop,
the micro-batching worker, the model registry), only without HTTP, so the numbers describe the
service. Boxes are the ground-truth 2D boxes of the visible masks, or those boxes jittered the
way training jitters them (the detector-like setting of the paper). Every random draw is seeded
by (seed, frame index), so a run gives the same numbers every time.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import numpy as np

from fsnet.shared.bop.reader import read_bop_frames
from fsnet.shared.data.box_jitter import BoxJitterConfig, jitter_bbox
from fsnet.shared.evaluation.evaluate import evaluate_frames
from fsnet.shared.inference import Estimator, InferenceMetrics, MicroBatcher, ModelRegistry, fsnet_factory
from fsnet.shared.inference.checkpoints import ModelLoadError, load_checkpoint_model, resolve_checkpoint
from fsnet.shared.inference.crop import training_crop
from fsnet.shared.inference.inputs import DecodedFrame, decode_frame_objects
from fsnet.shared.messages.frame import Frame
from fsnet.shared.messages.pose import PoseEstimate

BoxSource = Literal["gt", "jitter"]
def resolve_model(checkpoint: str | Path) -> Path:
    """A checkpoint directory, weights file or run folder (the CLI resolves ``default`` to the shipped model)."""
    path = Path(checkpoint)
    resolved = resolve_checkpoint(path)
    if resolved is None:
        raise ModelLoadError(f"{path} holds no checkpoint (model.safetensors + model.json)")
    return resolved


def jittered(decoded: DecodedFrame, rng: np.random.Generator, config: BoxJitterConfig) -> DecodedFrame:
    objects = [o if o.error else dataclasses.replace(o, bbox_xyxy=jitter_bbox(o.bbox_xyxy, config, rng))
               for o in decoded.objects]
    return dataclasses.replace(decoded, objects=objects)


def estimate_frames(estimator: Estimator, frames: Iterator[Frame], boxes: BoxSource, seed: int
                    ) -> Iterator[tuple[Frame, PoseEstimate]]:
    jitter = BoxJitterConfig()
    for index, frame in enumerate(frames):
        decoded = decode_frame_objects(frame)
        if boxes == "jitter":
            decoded = jittered(decoded, np.random.default_rng([seed, index]), jitter)
        estimate, _ = estimator.estimate(decoded)
        yield frame, estimate


def evaluate_checkpoint(checkpoint: str | Path, data: Path, out_dir: Path, boxes: BoxSource = "gt", seed: int = 0,
                        max_frames: int | None = None, n_overlays: int = 8, progress: bool = True,
                        draws_per_object: int = 1) -> tuple[dict, list[Path]]:
    """Evaluate a checkpoint on every frame of a BOP dataset, poses averaged over ``draws_per_object`` draws as
    ``fsnet serve`` averages them; writes the report into ``out_dir``."""
    path = resolve_model(checkpoint)
    model = load_checkpoint_model(path, functools.partial(fsnet_factory, draws_per_object=draws_per_object))
    metrics = InferenceMetrics()
    registry = ModelRegistry(metrics)
    registry.request_load(str(path), lambda: model)
    batcher = MicroBatcher(registry, metrics, max_batch=64, max_wait_s=0.0, max_queue=4)
    try:
        if not registry.wait_idle(120) or registry.current is None:
            raise ModelLoadError(f"{path} did not load")
        estimator = Estimator(registry, batcher, training_crop, metrics, deadline_s=600.0, seed=seed)
        frames = list(read_bop_frames(data))[:max_frames]
        title = f"{model.info.version} on {data} ({boxes} boxes)"
        stride = max(1, len(frames) // max(1, n_overlays))
        summary, files = evaluate_frames(estimate_frames(estimator, iter(frames), boxes, seed), out_dir,
                                         n_overlays=n_overlays, overlay_stride=stride, total=len(frames),
                                         progress=progress, title=title)
    finally:
        batcher.close()
        registry.close()
    provenance = {"checkpoint": str(path), "model_version": model.info.version, "sha256": model.info.sha256,
                  "data": str(data), "frames": len(frames), "boxes": boxes, "seed": seed,
                  "draws_per_object": draws_per_object}
    run_json = Path(out_dir) / "run.json"
    run_json.write_text(json.dumps(provenance, indent=2) + "\n")
    return summary, [*files, run_json]
