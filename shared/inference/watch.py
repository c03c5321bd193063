"""The rows behind ``fsnet watch``: the newest estimate of every camera, one row per object.

Only the text of each cell is worked out here; services/infer/watch.py draws it (rich).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from fsnet.shared.geometry.rotations import yaw_pitch_roll_deg
from fsnet.shared.messages import PoseEstimate

COLUMNS = ("camera", "seq", "category", "score", "translation m (x y z)", "yaw pitch roll deg", "size m (x y z)",
           "age s", "model")


@dataclass(frozen=True)
class _Entry:
    estimate: PoseEstimate
    received: float  # time.monotonic()


def _vec(values: list[float] | None, fmt: str) -> str:
    return " ".join(format(v, fmt) for v in values) if values is not None else "-"


class PoseTable:
    """Thread-safe: :meth:`update` runs on zenoh's callback thread, :meth:`render` on the display's."""

    def __init__(self) -> None:
        self._latest: dict[str, _Entry] = {}
        self._lock = threading.Lock()
        self.received = 0

    def update(self, estimate: PoseEstimate, _sample: object = None) -> None:
        with self._lock:
            self._latest[estimate.camera_id] = _Entry(estimate, time.monotonic())
            self.received += 1

    def rows(self, now: float | None = None) -> list[tuple[str, ...]]:
        now = time.monotonic() if now is None else now
        with self._lock:
            entries = sorted(self._latest.items())
        rows = []
        for camera, entry in entries:
            est = entry.estimate
            seq = "-" if est.source_seq is None else str(est.source_seq)
            for obj in est.objects:
                if obj.error is not None:
                    pose = ("-", f"error: {obj.error}", "-")
                else:
                    ypr = yaw_pitch_roll_deg(np.asarray(obj.rotation)).tolist()
                    pose = (_vec(obj.translation_m, "+.3f"), _vec(ypr, "+6.1f"), _vec(obj.size_m, ".3f"))
                rows.append((camera, seq, obj.category, f"{obj.score:.2f}", *pose, f"{now - entry.received:.1f}",
                             est.model_version))
        return rows
