"""``fsnet eval``: a checkpoint, a BOP dataset, the served inference path, and the report.

Estimates go through exactly what ``fsnet serve`` runs (shared/inference: the training crop,
the micro-batching worker, the model registry), only without HTTP, so the numbers describe the
service. Boxes are the ground-truth 2D boxes of the visible masks, those boxes jittered the way
training jitters them (the detector-like setting of the paper), a 2D detector's, or detections read
from a file (``--detections``: NOCS Mask R-CNN results or BOP detections, with their masks). With a
detector's or a file's, the detections' AP is reported too, and the posed detections are matched to
the ground truth as the NOCS protocol matches them (greedy by score, same category, 2D IoU >= 0.5):
a missed object fails every threshold, a detection that matches nothing is a counted false positive.
Every run also scores the estimates with the published protocol itself (shared/evaluation/nocs_protocol.py),
so a number here can be set beside a published table. Every random draw is seeded by (seed, frame
index), so a run gives the same numbers every time.

Frames are streamed: a DataLoader worker reads frame i + 1 from disk while frame i is estimated, and
nothing keeps a frame once it is scored (the evaluator holds one record per object, the detector
record one list of boxes per image, the protocol a few bits per prediction), so memory does not grow
with the dataset.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from torch.utils.data import DataLoader

from fsnet.shared.bop.frames import BopFrames
from fsnet.shared.bop.reader import ObjectMapping
from fsnet.shared.data.box_jitter import BoxJitterConfig, jitter_bbox
from fsnet.shared.detection.detector import Detector
from fsnet.shared.detection.evaluate import image_detections
from fsnet.shared.detection.external import DetectionFiles
from fsnet.shared.detection.metrics import ImageDetections, detection_ap, match_detections
from fsnet.shared.evaluation.evaluate import evaluate_frames
from fsnet.shared.evaluation.nocs_protocol import GroundTruthObject, NocsProtocol, PredictedObject
from fsnet.shared.inference import Estimator, InferenceMetrics, MicroBatcher, ModelRegistry, fsnet_factory
from fsnet.shared.inference.checkpoints import ModelLoadError, load_checkpoint_model, resolve_checkpoint
from fsnet.shared.inference.crop import training_crop
from fsnet.shared.inference.inputs import DecodedFrame, ObjectQuery, decode_frame_objects
from fsnet.shared.messages.frame import Frame
from fsnet.shared.messages.pose import DEFAULT_MIN_SCORE, PoseEstimate

BoxSource = Literal["gt", "jitter", "detector", "detections"]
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


@dataclass
class DetectorRecord:
    """What the detector (or the detections file) did over an evaluation: its AP inputs and the boxes the
    matching left over."""

    source: str
    images: list[ImageDetections] = dataclasses.field(default_factory=list)
    false_positives: int = 0
    missed: int = 0

    def summary(self, min_score: float) -> dict:
        ap = detection_ap(self.images)
        return {"source": self.source, "min_score": min_score, "mean_ap50": ap.mean_ap50, "mean_ap": ap.mean_ap,
                "false_positives": self.false_positives, "missed": self.missed,
                "per_category": {name: dataclasses.asdict(c) for name, c in ap.per_category.items()}}


def matched_to_ground_truth(frame: Frame, estimate: PoseEstimate, record: DetectorRecord) -> PoseEstimate:
    """The estimate's matched poses, each carrying its ground-truth object's instance id (see the module)."""
    gts = [o for o in frame.meta.objects if o.bbox_xyxy is not None]
    poses = estimate.objects
    match = match_detections(np.array([o.bbox_xyxy for o in gts], dtype=np.float64).reshape(-1, 4),
                             [o.category for o in gts],
                             np.array([p.bbox_xyxy for p in poses], dtype=np.float64).reshape(-1, 4),
                             [p.category for p in poses], np.array([p.score for p in poses], dtype=np.float64))
    record.false_positives += len(match.false_positives)
    record.missed += len(match.unmatched_gt)
    kept = [poses[d].model_copy(update={"instance_id": gts[g].instance_id}) for d, g in match.pairs]
    return estimate.model_copy(update={"objects": kept})


def _as_is(frame: Frame) -> Frame:
    """The DataLoader's collate for single frames: hand them over unchanged."""
    return frame


def streamed(frames: BopFrames, count: int, workers: int) -> Iterable[Frame]:
    """Frames ``0 .. count - 1`` in order, read ahead by ``workers`` processes (0: read in this thread)."""
    return DataLoader(frames, batch_size=None, sampler=range(count), collate_fn=_as_is, num_workers=workers,
                      prefetch_factor=2 if workers else None)


def protocol_image(frame: Frame, estimate: PoseEstimate) -> tuple[list[GroundTruthObject], list[PredictedObject]]:
    """A frame's visible objects and every pose asked for in it, as the NOCS protocol takes them; with
    ground-truth boxes, an annotated object without a box was never detected, so its failed pose is no prediction."""
    visible = [o for o in frame.meta.objects if o.bbox_xyxy is not None]
    gts = [GroundTruthObject(o.category, o.rotation_matrix(), np.asarray(o.translation_m), np.asarray(o.size_m),
                             o.symmetric_about_y()) for o in visible]
    asked = [p for p in estimate.objects if p.instance_id is None or p.instance_id in {o.instance_id for o in visible}]
    preds = [PredictedObject(p.category, p.score, np.asarray(p.rotation), np.asarray(p.translation_m),
                             np.asarray(p.size_m)) if p.error is None and p.rotation is not None
             else PredictedObject(p.category, p.score) for p in asked]
    return gts, preds


@dataclass
class BoxChoice:
    """Where an evaluation's 2D boxes come from (``boxes``) and what that source needs."""

    boxes: BoxSource
    seed: int
    detector: Detector | None = None
    detections: DetectionFiles | None = None
    image_keys: Callable[[int], tuple[int, int]] | None = None  # frame index -> (scene_id, im_id)
    min_score: float = DEFAULT_MIN_SCORE

    def queries(self, index: int, frame: Frame, record: DetectorRecord | None) -> DecodedFrame:
        """Frame ``index`` with the objects to pose."""
        decoded = decode_frame_objects(frame)
        if self.boxes == "jitter":
            return jittered(decoded, np.random.default_rng([self.seed, index]), BoxJitterConfig())
        if self.boxes == "detector":
            # every box the network keeps, for the AP
            found = self.detector.detect(frame.rgb, frame.depth_m, fx_px=frame.meta.intrinsics.fx)
            record.images.append(image_detections(frame, found))
            objects = [ObjectQuery(d.category, d.score, d.bbox_xyxy) for d in found if d.score >= self.min_score]
            return dataclasses.replace(decoded, objects=objects)
        if self.boxes == "detections":
            height, width = frame.depth.shape
            found = self.detections.image(*self.image_keys(index), height, width)
            record.images.append(image_detections(frame, found))
            objects = [ObjectQuery(d.category, d.score, d.bbox_xyxy, mask=d.mask) for d in found]
            return dataclasses.replace(decoded, objects=objects)
        return decoded


def estimate_frames(estimator: Estimator, frames: Iterable[Frame], choice: BoxChoice,
                    record: DetectorRecord | None = None,
                    protocol: NocsProtocol | None = None) -> Iterator[tuple[Frame, PoseEstimate]]:
    """Each frame with its estimate, matched to the ground truth when the boxes are detections; every
    estimate as it came also goes to ``protocol``."""
    for index, frame in enumerate(frames):
        estimate, _ = estimator.estimate(choice.queries(index, frame, record))
        if protocol is not None:
            protocol.add_image(*protocol_image(frame, estimate))
        yield frame, (matched_to_ground_truth(frame, estimate, record) if record is not None else estimate)


def evaluate_checkpoint(checkpoint: str | Path, data: Path, out_dir: Path, boxes: BoxSource = "gt", seed: int = 0,
                        max_frames: int | None = None, n_overlays: int = 8, progress: bool = True,
                        draws_per_object: int = 1, detector: str | Path | None = None,
                        min_score: float = DEFAULT_MIN_SCORE,
                        category_map: Mapping[int, ObjectMapping] | None = None,
                        workers: int = 1, detections: Path | None = None) -> tuple[dict, list[Path]]:
    """Evaluate a checkpoint on every frame of a BOP dataset, poses averaged over ``draws_per_object`` draws as
    ``fsnet serve`` averages them; writes the report into ``out_dir``. ``boxes="detector"`` takes the
    2D boxes from the detector folder ``detector`` (those scoring ``min_score`` or more),
    ``boxes="detections"`` every detection of the file or folder ``detections``
    (shared/detection/external.py); ``category_map`` reads a public BOP dataset (shared/bop/reader.py), and
    the obj_ids of a BOP detections file; ``workers`` processes read the frames ahead."""
    if boxes == "detector" and detector is None:
        raise ValueError("--boxes detector needs a detector (--detector)")
    if (boxes == "detections") != (detections is not None):
        raise ValueError("--detections FILE and --boxes detections go together")
    path = resolve_model(checkpoint)  # the cheap checks first: a wrong --checkpoint is named before the data is read
    frames = BopFrames([data], category_map)
    if boxes == "detections" and len(set(frames.splits)) != 1:
        raise ValueError(f"--detections are keyed by scene and image: --data must be one split, and {data} holds "
                         f"{sorted(set(frames.splits))}")
    count = len(frames) if max_frames is None else min(max_frames, len(frames))
    choice = BoxChoice(boxes, seed, min_score=min_score,
                       detector=Detector.load(detector) if boxes == "detector" else None,
                       detections=DetectionFiles(detections, category_map) if detections is not None else None,
                       image_keys=lambda index: frames.image_key(index)[1:])
    record = None
    if boxes in ("detector", "detections"):
        record = DetectorRecord("detector" if boxes == "detector" else f"detections from {detections}")
    protocol = NocsProtocol()
    model = load_checkpoint_model(path, functools.partial(fsnet_factory, draws_per_object=draws_per_object))
    metrics = InferenceMetrics()
    registry = ModelRegistry(metrics)
    registry.request_load(str(path), lambda: model)
    batcher = MicroBatcher(registry, metrics, max_batch=64, max_wait_s=0.0, max_queue=4)
    try:
        if not registry.wait_idle(120) or registry.current is None:
            raise ModelLoadError(f"{path} did not load")
        estimator = Estimator(registry, batcher, training_crop, metrics, deadline_s=600.0, seed=seed)
        title = f"{model.info.version} on {data} ({boxes} boxes)"
        stride = max(1, count // max(1, n_overlays))
        pairs = estimate_frames(estimator, streamed(frames, count, workers), choice, record, protocol)

        def extra() -> dict:
            out = {"nocs_protocol": protocol.summary()}
            if record is not None:
                out["detection"] = record.summary(min_score if boxes == "detector" else 0.0)
            if choice.detections is not None:
                counts = choice.detections.counts
                out["detection"].update(images_without_entry=counts.images_without_entry,
                                        unmapped_detections={str(k): v for k, v in sorted(counts.unmapped.items())})
            return out

        summary, files = evaluate_frames(pairs, out_dir, n_overlays=n_overlays, overlay_stride=stride,
                                         total=count, progress=progress, title=title, extra=extra)
    finally:
        batcher.close()
        registry.close()
    provenance = {"checkpoint": str(path), "model_version": model.info.version, "sha256": model.info.sha256,
                  "data": str(data), "frames": count, "boxes": boxes, "seed": seed,
                  "draws_per_object": draws_per_object,
                  **({"detector": str(detector), "min_score": min_score} if boxes == "detector" else {}),
                  **({"detections": str(detections)} if detections is not None else {})}
    run_json = Path(out_dir) / "run.json"
    run_json.write_text(json.dumps(provenance, indent=2) + "\n")
    return summary, [*files, run_json]
