"""The live status line of ``fsnet up``: frame rate, training progress, served model, pose error.

Fed from zenoh callbacks (frames, poses, model announcements) and from the trainer's metrics
CSV; every method is cheap and thread-safe so callbacks never block.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fsnet.shared.categories import is_symmetric
from fsnet.shared.detection.metrics import match_detections
from fsnet.shared.geometry.rotations import rotation_error_deg
from fsnet.shared.messages.frame import FrameMeta, ObjectAnnotation
from fsnet.shared.messages.model import ModelAnnouncement
from fsnet.shared.messages.pose import ObjectPose, PoseEstimate
from fsnet.shared.train.metrics import METRICS_CSV
from fsnet.shared.train.promotion_log import PromotionDecision, read_decisions, served_score

_KEEP_FRAMES = 256
_WINDOW_S = 10.0


@dataclass(frozen=True)
class StatusSnapshot:
    frames_per_s: float
    frames_total: int
    poses_total: int
    model_version: str | None
    train_step: int | None
    train_loss: float | None
    rot_err_deg: float | None  # median over the matched objects of the last window
    trans_err_cm: float | None
    matched_objects: int
    served_score: float | None = None  # the promotion gate's bar (shared/train/promotion.py), lower is better
    candidate: PromotionDecision | None = None  # the gate's latest decision

    def line(self) -> str:
        def fmt(value: float | None, spec: str) -> str:
            return "-" if value is None or math.isnan(value) else format(value, spec)

        return (f"frames {self.frames_per_s:5.1f}/s ({self.frames_total}) | "
                f"train step {self.train_step if self.train_step is not None else '-'} "
                f"loss {fmt(self.train_loss, '.4f')} | model {self.model_version or '-'} | "
                f"poses {self.poses_total}: rot {fmt(self.rot_err_deg, '.1f')} deg, "
                f"trans {fmt(self.trans_err_cm, '.1f')} cm (median of {self.matched_objects}){self._gate()}")

    def _gate(self) -> str:
        if self.candidate is None and self.served_score is None:
            return ""
        served = "-" if self.served_score is None else f"{self.served_score:.2f}"
        last = "" if self.candidate is None else (
            f", candidate step {self.candidate.step} {self.candidate.score:.2f} "
            f"{'promoted' if self.candidate.promoted else 'held back'}")
        return f" | gate: served {served}{last}"


def _with_truth(objects: list[ObjectPose], gt: dict[int, ObjectAnnotation]
                ) -> list[tuple[ObjectPose, ObjectAnnotation]]:
    """Each pose with its ground-truth object: by ``instance_id`` (boxes from the labels), else (boxes from
    the detector) by the NOCS matching, greedy by score at 2D IoU >= 0.5 (shared/detection/metrics.py)."""
    pairs = [(o, gt[o.instance_id]) for o in objects if o.instance_id is not None and o.instance_id in gt]
    detected = [o for o in objects if o.instance_id is None]
    visible = [a for a in gt.values() if a.bbox_xyxy is not None]
    if detected and visible:
        match = match_detections(np.array([a.bbox_xyxy for a in visible], dtype=np.float64),
                                 [a.category for a in visible],
                                 np.array([o.bbox_xyxy for o in detected], dtype=np.float64),
                                 [o.category for o in detected], np.array([o.score for o in detected]))
        pairs += [(detected[d], visible[g]) for d, g in match.pairs]
    return pairs


class PipelineStatus:
    def __init__(self, run_dir: Path | None = None):
        self._lock = threading.Lock()
        self._frame_times: deque[float] = deque()
        self._frames_total = 0
        self._poses_total = 0
        self._gt: OrderedDict[tuple[str, int], dict[int, ObjectAnnotation]] = OrderedDict()
        self._errors: deque[tuple[float, float, float]] = deque()  # (time, rot deg, trans cm)
        self._model_version: str | None = None
        self._run_dir = run_dir

    def on_frame(self, meta: FrameMeta) -> None:
        now = time.monotonic()
        with self._lock:
            self._frames_total += 1
            self._frame_times.append(now)
            self._gt[(meta.source_id, meta.seq)] = {a.instance_id: a for a in meta.objects}
            while len(self._gt) > _KEEP_FRAMES:
                self._gt.popitem(last=False)

    def on_pose(self, estimate: PoseEstimate) -> None:
        now = time.monotonic()
        with self._lock:
            self._poses_total += 1
            gt = self._gt.get((estimate.camera_id, estimate.source_seq)) if estimate.source_seq is not None else None
            if gt is None:
                return
            for obj, truth in _with_truth(estimate.objects, gt):
                if obj.rotation is None or obj.translation_m is None:
                    continue
                handle = True if truth.handle_visible is None else truth.handle_visible
                rot = float(rotation_error_deg(np.asarray(obj.rotation), truth.rotation_matrix(),
                                               is_symmetric(truth.category, handle)))
                trans = 100.0 * float(np.linalg.norm(np.subtract(obj.translation_m, truth.translation_m)))
                self._errors.append((now, rot, trans))

    def on_model(self, announcement: ModelAnnouncement) -> None:
        with self._lock:
            self._model_version = announcement.version

    def snapshot(self) -> StatusSnapshot:
        now = time.monotonic()
        with self._lock:
            while self._frame_times and now - self._frame_times[0] > _WINDOW_S:
                self._frame_times.popleft()
            while self._errors and now - self._errors[0][0] > 6 * _WINDOW_S:
                self._errors.popleft()
            span = now - self._frame_times[0] if len(self._frame_times) > 1 else 0.0
            fps = (len(self._frame_times) - 1) / span if span > 0 else 0.0
            rot = [e[1] for e in self._errors]
            trans = [e[2] for e in self._errors]
            step, loss = read_last_metrics(self._run_dir / METRICS_CSV if self._run_dir else None)
            decisions = read_decisions(self._run_dir) if self._run_dir else []
            return StatusSnapshot(frames_per_s=fps, frames_total=self._frames_total, poses_total=self._poses_total,
                                  model_version=self._model_version, train_step=step, train_loss=loss,
                                  rot_err_deg=float(np.median(rot)) if rot else None,
                                  trans_err_cm=float(np.median(trans)) if trans else None,
                                  matched_objects=len(rot), served_score=served_score(decisions),
                                  candidate=decisions[-1] if decisions else None)


def read_last_metrics(path: Path | None) -> tuple[int | None, float | None]:
    """Step and loss of the last complete row of a metrics CSV (reads only its tail)."""
    if path is None or not path.is_file():
        return None, None
    with open(path, "rb") as f:
        header = f.readline().decode().strip().split(",")
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - 4096))
        lines = f.read().decode(errors="replace").splitlines()
    rows = [line.split(",") for line in lines[1:] if line.count(",") == len(header) - 1]
    if not rows or "step" not in header or "loss" not in header:
        return None, None
    last = dict(zip(header, rows[-1], strict=True))
    try:
        return int(float(last["step"])), float(last["loss"])
    except ValueError:
        return None, None
